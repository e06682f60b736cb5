"""A built path as arrays only (neurotrack.path_transfer): loaded back, it is the same path.

The daemon builds paths in a worker process and loads what comes back on its event
loop, a slice a tick; these claims are what make that safe.
"""

from __future__ import annotations

import pickle

import numpy as np

from neurotrack.path_transfer import PathTables
from neurotrack.speed_profile import PathBudgetError
from neurotrack.waypoints import PathLimits, WaypointOptions, WaypointPath

LIMITS = PathLimits(cruise_speed_mps=1.5, max_accel_mps2=0.6, max_lateral_accel_mps2=0.8,
                    max_yaw_rate_rad_s=0.9, start_tau_s=0.5)

#   (0,10) +-------+ (10,10)
#          |       |            a square with a stop at (10, 10), then a zig-zag
#   (0,0)  +-------+ (10,0)
POINTS = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 3.0), (3.0, 3.5),
          (5.0, 0.5), (8.0, 4.0)]
OPTIONS = tuple(WaypointOptions(hold_s=2.0) if i == 2 else WaypointOptions(accept_radius_m=0.5)
                for i in range(len(POINTS)))


def _loaded(tables: PathTables) -> tuple[WaypointPath, int]:
    """The path assembled from ``tables`` and the number of steps it took."""
    steps = WaypointPath.assemble(tables)
    count = 0
    while True:
        try:
            next(steps)
        except StopIteration as done:
            path: WaypointPath = done.value
            return path, count
        count += 1
        assert count < 10_000, "the assembly must end"


def _built() -> WaypointPath:
    return WaypointPath.build(POINTS, LIMITS, 0.4, 0.3, options=OPTIONS)


def test_a_path_loaded_from_its_arrays_answers_every_query_as_the_one_built() -> None:
    built = _built()
    loaded, _ = _loaded(pickle.loads(pickle.dumps(built.tables())))
    assert loaded.length_m == built.length_m
    assert loaded.duration_s == built.duration_s
    assert loaded.waypoint_s == built.waypoint_s
    assert loaded.waypoint_hold_s == built.waypoint_hold_s == (0.0, 0.0, 2.0, *[0.0] * 5)
    assert loaded.waypoint_accept_m == built.waypoint_accept_m
    assert loaded.end_pose == built.end_pose
    for t in np.linspace(-1.0, built.duration_s + 1.0, 701).tolist():
        assert loaded.sample(t) == built.sample(t)  # exactly: the same numbers
    for s in np.linspace(0.0, built.length_m, 301).tolist():
        assert loaded.geometry_at_s(s) == built.geometry_at_s(s)
        assert loaded.time_at_s(s) == built.time_at_s(s)
    for x, y in [(5.0, -1.0), (11.0, 5.0), (2.0, 3.2), (40.0, 40.0), (6.0, 2.0)]:
        assert loaded.project(x, y) == built.project(x, y)
        assert loaded.project(x, y, s_hint=12.0) == built.project(x, y, s_hint=12.0)
        assert loaded.project_within(x, y, 5.0, 25.0) == built.project_within(x, y, 5.0, 25.0)
        assert loaded.cross_track_m(x, y) == built.cross_track_m(x, y)


def test_a_path_s_tables_are_arrays_and_small_tuples_only() -> None:
    tables = _built().tables()
    for name in PathTables.__slots__:
        value = getattr(tables, name)
        if name == "limits":
            continue
        if isinstance(value, tuple):  # one entry per waypoint
            assert len(value) == len(POINTS), name
        elif name == "index":
            for part in type(value).__slots__:
                field = getattr(value, part)
                assert all(isinstance(a, np.ndarray) for a in
                           (field if isinstance(field, tuple) else (field,))), part
        else:
            assert isinstance(value, np.ndarray), name


def test_a_long_path_is_loaded_in_many_short_steps() -> None:
    #   a 100-corner zig-zag: thousands of nodes, so chunks of 4096 rows make steps
    zigzag = [(20.0 * i, 15.0 * (i % 2)) for i in range(100)]
    built = WaypointPath.build(zigzag, LIMITS)
    loaded, steps = _loaded(built.tables())
    assert built.tables().nodes > 4096
    assert steps >= 8  # lists of s, v, a, t, chord rows, piece rows, boxes: one or more each
    assert loaded.sample(30.0) == built.sample(30.0)


def test_a_refused_path_s_error_pickles_with_its_numbers() -> None:
    error = PathBudgetError(200_217, 148_000, 27_986_000.0)
    copy = pickle.loads(pickle.dumps(error))
    assert (type(copy), str(copy), copy.nodes, copy.budget) == (
        PathBudgetError, str(error), 200_217, 148_000)
