"""Bounded path building: a straight costs a few nodes whatever its length, the
budget is checked before anything is allocated, and sampling stays exact."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.path_geometry import clean_points, fit_corners, lay_pieces
from neurotrack.speed_profile import cell_kappa, fine_zones, node_grid, speed_profile
from neurotrack.waypoints import (
    MAX_PATH_NODES,
    PathBudgetError,
    PathLimits,
    WaypointPath,
    path_nodes,
)

LIMITS = PathLimits(cruise_speed_mps=2.0, max_accel_mps2=0.5)


def square(side_m: float, n: int) -> list[tuple[float, float]]:
    """n items on the corners of a square centred on the origin (every leg side_m)."""
    corners = [(0.0, 0.0), (side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    return [(x - side_m / 2, y - side_m / 2) for x, y in (corners[i % 4] for i in range(n))]


def pieces_of(points: list[tuple[float, float]], limits: PathLimits) -> np.ndarray:
    vertices, _ = clean_points(points)
    names = [f"v{i}" for i in range(len(vertices))]
    deflection, fillet, tangent = fit_corners(vertices, limits.corner_radius_m, names)
    pieces, _ = lay_pieces(vertices, deflection, fillet, tangent)
    return pieces


def test_a_straight_costs_the_same_nodes_at_100_m_and_at_14_km() -> None:
    short = WaypointPath.build([(0.0, 0.0), (100.0, 0.0)], LIMITS)
    long = WaypointPath.build([(0.0, 0.0), (14_000.0, 0.0)], LIMITS)
    assert len(long._s_list) == len(short._s_list) < 1000
    assert long.length_m == pytest.approx(14_000.0)


def test_the_middle_of_a_long_straight_is_driven_at_cruise_speed() -> None:
    path = WaypointPath.build([(0.0, 0.0), (14_000.0, 0.0), (14_000.0, 14_000.0)], LIMITS)
    for s in (500.0, 7000.0, 13_000.0, 20_000.0):
        assert path.speed_at_s(s) == pytest.approx(LIMITS.cruise_speed_mps)
    # 28 km at 2 m/s, plus what the ramp, the corner and the stop cost: minutes, not hours.
    assert 14_000.0 < path.duration_s < 14_000.0 + 60.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-400, 400), st.floats(-400, 400)), min_size=2, max_size=8),
       st.floats(0.3, 3.0), st.floats(0.2, 2.0))
def test_coarse_straights_give_the_speed_profile_of_fine_sampling_everywhere(
        points: list[tuple[float, float]], cruise: float, accel: float) -> None:
    limits = PathLimits(cruise_speed_mps=cruise, max_accel_mps2=accel)
    try:
        pieces = pieces_of(points, limits)
    except ValueError:
        return  # not a drivable path: nothing to compare
    ramp = np.zeros(0)
    fine = node_grid(pieces, ramp)
    coarse = node_grid(pieces, ramp, *fine_zones(limits, 0.0))
    v_fine = speed_profile(fine, cell_kappa(pieces, fine), limits, 0.0)
    v_coarse = speed_profile(coarse, cell_kappa(pieces, coarse), limits, 0.0)
    assert len(coarse) <= len(fine)
    # v^2 is linear in s within a cell: the coarse profile read at the fine nodes.
    # Where both grids have nodes the profiles agree to what node placement moves: the
    # corner between accelerating and cruising is cut within one cell (2 a ds in v^2).
    v2_at_fine = np.interp(fine, coarse, v_coarse**2)
    assert v2_at_fine == pytest.approx(v_fine**2, abs=2.0 * accel * 0.5 + 1e-9)
    # Both are within the limits (node placement moves where a cell cuts the corner
    # between accelerating and cruising, by ~1e-5 m/s either way).
    assert np.all(np.abs(np.diff(v_coarse**2) / (2.0 * np.diff(coarse))) <= accel * (1 + 1e-9))
    assert np.all(v_coarse <= cruise * (1 + 1e-12))


def test_a_point_beside_the_middle_of_a_long_straight_projects_onto_it() -> None:
    # One chord 13 km long: not in the 2 m grid, but found by every whole-path query.
    path = WaypointPath.build([(0.0, 0.0), (14_000.0, 0.0), (14_000.0, 50.0)], LIMITS)
    s = path.project(7000.3, 3.0)
    assert s == pytest.approx(7000.3, abs=1e-6)
    assert path.cross_track_m(7000.3, 3.0) == pytest.approx(3.0, abs=1e-6)
    assert path.cross_track_m(14_003.0, 25.0) == pytest.approx(3.0, abs=0.05)


def test_the_2000_item_mission_on_a_14_km_square_fits_the_budget() -> None:
    # The adversarial test's mission (issue 10, finding 1): 28 000 km of path. It used to
    # cost ~0.14 s and 21 MB per leg (56 million nodes); now a few dozen nodes a leg.
    points = square(14_000.0, 2000)
    needed = path_nodes(points, PathLimits())
    assert needed < MAX_PATH_NODES - 2000  # room for the rover's first leg
    path = WaypointPath.build(points, PathLimits())
    assert len(path._s_list) <= needed
    assert path.length_m > 27_000_000.0


def test_a_path_over_the_budget_is_refused_naming_the_limit_before_it_is_built() -> None:
    # Wide corners are sampled finely: 200 corners of 100 m radius need ~0.3 M nodes.
    limits = PathLimits(turn_radius_m=100.0)
    points = square(14_000.0, 200)
    needed = path_nodes(points, limits)
    assert needed > MAX_PATH_NODES
    with pytest.raises(PathBudgetError, match=f"over the limit of {MAX_PATH_NODES}") as err:
        WaypointPath.build(points, limits)
    assert err.value.nodes == needed
    assert err.value.budget == MAX_PATH_NODES


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000)),
                min_size=2, max_size=12))
def test_path_nodes_is_what_a_build_from_rest_costs_at_most(
        points: list[tuple[float, float]]) -> None:
    try:
        needed = path_nodes(points, LIMITS)
    except ValueError as exc:
        refused = str(exc)
    else:
        refused = None
    if refused is not None:  # refused for the same reason as a build is
        with pytest.raises(ValueError, match=r"turns by|distinct") as also:
            WaypointPath.build(points, LIMITS)
        assert str(also.value) == refused
        return
    path = WaypointPath.build(points, LIMITS, max_nodes=needed)
    assert len(path._s_list) <= needed
    assert math.isfinite(path.duration_s)
