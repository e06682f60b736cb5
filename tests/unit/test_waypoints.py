"""Waypoint paths: smooth geometry, a speed profile within the limits, O(log n) queries."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.geometry import wrap_angle
from neurotrack.waypoints import MERGE_DISTANCE_M, PathLimits, WaypointPath
from tests.counting import python_lines_executed

LIMITS = PathLimits(
    cruise_speed_mps=1.5,
    max_accel_mps2=0.6,
    max_lateral_accel_mps2=0.8,
    max_yaw_rate_rad_s=0.9,
    start_tau_s=0.5,
)

#   (0,10) +-------+ (10,10)
#          |       |
#          |       +------ (18, 0)  hairpin-ish, a short leg, a zig-zag
#   (0,0)  +--> (10,0)
SQUARE: list[list[float]] = [[0, 0], [10, 0], [10, 10], [0, 10], [0, 3], [3, 3.5], [5, 0.5], [8, 4]]


def _dense(path: WaypointPath, dt: float = 0.002) -> list[tuple[float, ...]]:
    ts = np.arange(0.0, path.duration_s + dt, dt)
    rows: list[tuple[float, ...]] = []
    for t in ts.tolist():
        d = path.sample(t)
        rows.append((t, d.x, d.y, d.theta, d.v, d.w))
    return rows


@pytest.fixture(scope="module")
def square() -> WaypointPath:
    return WaypointPath.build(SQUARE, LIMITS)


def test_heading_and_position_are_continuous_between_fine_samples(square: WaypointPath) -> None:
    rows = _dense(square)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        assert abs(wrap_angle(b[3] - a[3])) <= LIMITS.max_yaw_rate_rad_s * dt * 1.01 + 1e-9
        assert math.hypot(b[1] - a[1], b[2] - a[2]) <= LIMITS.cruise_speed_mps * dt * 1.01


def test_position_moves_along_the_heading(square: WaypointPath) -> None:
    """The reference obeys the unicycle it is meant for: dP/dt = v (cos th, sin th)."""
    rows = _dense(square)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        mid_th = a[3] + 0.5 * wrap_angle(b[3] - a[3])
        mid_v = 0.5 * (a[4] + b[4])
        assert b[1] - a[1] == pytest.approx(mid_v * math.cos(mid_th) * dt, abs=2e-6)
        assert b[2] - a[2] == pytest.approx(mid_v * math.sin(mid_th) * dt, abs=2e-6)


def test_yaw_rate_has_no_steps_because_curvature_is_continuous(square: WaypointPath) -> None:
    rows = _dense(square)
    steps = [abs(b[5] - a[5]) for a, b in itertools.pairwise(rows)]
    # A circular fillet without clothoids would step w by ~v/R = 0.9 rad/s in one sample.
    assert max(steps) < 0.02


def test_speed_stays_within_every_limit(square: WaypointPath) -> None:
    rows = _dense(square)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        assert abs(b[4] - a[4]) / dt <= LIMITS.max_accel_mps2 * 1.001 + 1e-9
    for _, _, _, _, v, w in rows:
        assert 0.0 <= v <= LIMITS.cruise_speed_mps + 1e-9
        assert abs(w) <= LIMITS.max_yaw_rate_rad_s * 1.001
        assert abs(v * w) <= LIMITS.max_lateral_accel_mps2 * 1.001  # v^2 kappa = v w
    assert max(r[4] for r in rows) == pytest.approx(LIMITS.cruise_speed_mps, rel=1e-3)


def test_path_starts_from_rest_and_stops_at_the_last_point(square: WaypointPath) -> None:
    first, last = square.sample(0.0), square.sample(square.duration_s)
    assert (first.x, first.y, first.v, first.w) == (0.0, 0.0, 0.0, 0.0)
    assert (last.x, last.y) == pytest.approx((8.0, 4.0), abs=1e-9)
    assert last.v == 0.0
    assert square.sample(square.duration_s + 100.0) == last
    assert square.end_pose.x == pytest.approx(8.0)


def test_start_follows_the_paper_ramp_when_the_acceleration_limit_allows_it() -> None:
    limits = PathLimits(cruise_speed_mps=1.0, max_accel_mps2=5.0, start_tau_s=0.5)
    path = WaypointPath.build([[0, 0], [30, 0]], limits)
    for t in (0.1, 0.3, 0.5, 1.0, 2.0):
        assert path.sample(t).v == pytest.approx(1.0 - math.exp(-t / 0.5), abs=0.01)


def test_sampling_is_monotone_in_arc_length(square: WaypointPath) -> None:
    ss = [square.timing(float(t))[0] for t in np.linspace(0, square.duration_s, 5000)]
    assert all(b >= a for a, b in itertools.pairwise(ss))
    assert ss[-1] == pytest.approx(square.length_m)


def test_waypoint_arc_lengths_are_ordered_and_closest_to_their_points(square: WaypointPath) -> None:
    s = square.waypoint_s
    assert s[0] == 0.0
    assert s[-1] == pytest.approx(square.length_m)
    assert all(b > a for a, b in itertools.pairwise(s))
    for point, s_wp in zip(SQUARE, s, strict=True):
        x, y = float(point[0]), float(point[1])
        assert square.project(x, y, s_hint=s_wp) == pytest.approx(s_wp, abs=1e-3)


def test_tight_corners_shrink_the_fillet_instead_of_making_a_kink() -> None:
    path = WaypointPath.build([[0, 0], [5, 0], [5, 0.3], [10, 0.3]], LIMITS)
    rows = _dense(path)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        assert abs(wrap_angle(b[3] - a[3])) <= LIMITS.max_yaw_rate_rad_s * dt * 1.01 + 1e-9
    assert path.cross_track_m(5.0, 0.15) < 0.15  # still passes near the short leg


def test_project_with_a_hint_stays_on_its_leg_at_a_crossing() -> None:
    #      (5,5)
    #       /\        the path crosses itself at (5, 0)
    # (0,0)-x-------(10,0)... no: a figure with legs crossing at x = 5
    path = WaypointPath.build([[0, 0], [10, 0], [10, 5], [5, 5], [5, -5]], LIMITS)
    s_first = path.project(5.0, 0.0, s_hint=5.0)
    s_second = path.project(5.0, 0.0, s_hint=path.waypoint_s[3] + 5.0)
    assert s_first == pytest.approx(5.0, abs=1e-6)
    assert s_second > path.waypoint_s[3] + 4.0
    assert path.cross_track_m(5.0, 0.0) == pytest.approx(0.0, abs=1e-6)


def test_cross_track_is_the_distance_to_the_path(square: WaypointPath) -> None:
    assert square.cross_track_m(5.0, -0.7) == pytest.approx(0.7, abs=1e-9)
    assert square.cross_track_m(10.4, 5.0) == pytest.approx(0.4, abs=1e-9)
    assert square.cross_track_m(-1.0, -1.0) == pytest.approx(math.sqrt(2.0), abs=1e-9)


def test_takeover_with_start_speed_and_heading_has_no_jump() -> None:
    # Rover at (2, 1) heading north-west at 0.8 m/s; new mission goes east.
    heading = 0.75 * math.pi
    path = WaypointPath.build(
        [[2, 1], [12, 1], [12, 8]], LIMITS, start_speed_mps=0.8, start_heading_rad=heading
    )
    first = path.sample(0.0)
    assert (first.x, first.y, first.theta, first.v) == pytest.approx((2, 1, heading, 0.8))
    rows = _dense(path)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        assert abs(b[4] - a[4]) / dt <= LIMITS.max_accel_mps2 * 1.001 + 1e-9
        assert abs(wrap_angle(b[3] - a[3])) <= LIMITS.max_yaw_rate_rad_s * dt * 1.01 + 1e-9
    assert (path.end_pose.x, path.end_pose.y) == pytest.approx((12.0, 8.0))
    assert path.waypoint_s[0] == 0.0
    assert len(path.waypoint_s) == 3


def test_takeover_faster_than_cruise_brakes_smoothly() -> None:
    path = WaypointPath.build([[0, 0], [20, 0]], LIMITS, start_speed_mps=2.0)
    rows = _dense(path)
    assert rows[0][4] == pytest.approx(2.0)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        assert abs(b[4] - a[4]) / dt <= LIMITS.max_accel_mps2 * 1.001


def test_sampling_work_does_not_grow_with_the_number_of_waypoints() -> None:
    # Counted, not timed (timings are for benchmarks/): on the same zig-zag, the
    # Python work of one sample is the same for 10 and 10 000 waypoints, because
    # the table look-ups are C-level bisections, O(log n).
    def zigzag(n: int) -> list[list[float]]:
        return [[6.0 * i, 3.0 * (i % 2)] for i in range(n)]

    small = WaypointPath.build(zigzag(10), PathLimits())
    # 330 000 nodes: over the default budget (a mission holds at most 2000 items).
    large = WaypointPath.build(zigzag(10_000), PathLimits(), max_nodes=400_000)
    assert len(large.waypoint_s) == 10_000
    # Times within the first legs, where both paths have the same pieces.
    for t in np.linspace(0.5, 0.5 * small.duration_s, 25).tolist():
        lines_small = python_lines_executed(lambda t=t: small.sample(t))  # type: ignore[misc]
        lines_large = python_lines_executed(lambda t=t: large.sample(t))  # type: ignore[misc]
        assert lines_large == lines_small, (t, lines_small, lines_large)


@pytest.mark.parametrize(
    ("points", "match"),
    [
        ([[0, 0]], "at least 2 distinct"),
        ([[0, 0], [0, 0.0001]], "at least 2 distinct"),
        ([[0, 0], [1, math.nan]], "waypoint 1 is not finite"),
        ([[0, 0], [1, 2, 3]], r"\[x, y\] pairs"),
        ([[0, 0], [10, 0], [0, 0.1]], "turns by 179.4 deg at waypoint 1"),
        ("abc", r"\[x, y\] pairs"),
    ],
)
def test_bad_waypoints_are_rejected_naming_the_problem(points: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        WaypointPath.build(points, LIMITS)  # type: ignore[arg-type]


def test_duplicate_consecutive_points_are_merged() -> None:
    path = WaypointPath.build([[0, 0], [0, 0], [5, 0], [5, MERGE_DISTANCE_M / 2], [5, 5]], LIMITS)
    assert len(path.waypoint_s) == 5
    assert path.waypoint_s[0] == path.waypoint_s[1] == 0.0
    assert path.waypoint_s[2] == path.waypoint_s[3]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("cruise_speed_mps", 0.0),
        ("max_accel_mps2", -1.0),
        ("max_lateral_accel_mps2", math.inf),
        ("max_yaw_rate_rad_s", math.nan),
        ("turn_radius_m", 0.0),
        ("start_tau_s", -0.1),
        ("arrival_tolerance_m", 0.0),
    ],
)
def test_bad_limits_are_rejected_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"PathLimits.{field}"):
        PathLimits(**{field: value})


def test_default_corner_radius_is_the_tightest_the_limits_allow_at_cruise() -> None:
    assert LIMITS.min_turn_radius_m == pytest.approx(max(1.5**2 / 0.8, 1.5 / 0.9))
    path = WaypointPath.build([[0, 0], [20, 0], [20, 20]], LIMITS)
    mid = path.waypoint_s[1]
    # The arc in the middle of the fillet has exactly that radius; cruise is kept there.
    assert path.curvature_at_s(mid) == pytest.approx(1.0 / LIMITS.min_turn_radius_m)
    assert path.speed_at_s(mid) == pytest.approx(LIMITS.cruise_speed_mps, rel=1e-6)


def test_whole_path_projection_finds_the_nearest_point_near_and_far() -> None:
    rng = np.random.default_rng(3)
    heading = np.cumsum(rng.uniform(-1.5, 1.5, 300))
    step = rng.uniform(1.0, 6.0, 300)
    points = np.cumsum(np.c_[step * np.cos(heading), step * np.sin(heading)], axis=0)
    path = WaypointPath.build(points, PathLimits())
    dense = [path.sample_at_s(s) for s in np.linspace(0.0, path.length_m, 40_000).tolist()]
    xs = np.array([d.x for d in dense])
    ys = np.array([d.y for d in dense])
    lo, hi = points.min(axis=0) - 60.0, points.max(axis=0) + 60.0
    queries = [(float(x), float(y)) for x, y in rng.uniform(lo, hi, (150, 2))]
    queries += [(d.x + 0.3, d.y - 0.2) for d in dense[::400]]
    for x, y in queries:
        brute = float(np.min(np.hypot(xs - x, ys - y)))
        # dense samples are <= 0.03 m apart, so brute force is within 0.015 m above the truth
        assert path.cross_track_m(x, y) == pytest.approx(brute, abs=0.016)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=12
    ),
    st.floats(0.0, 2.0),
    st.one_of(st.none(), st.floats(-math.pi, math.pi)),
)
def test_any_buildable_path_is_smooth_and_within_limits(
    points: list[tuple[float, float]], start_speed: float, start_heading: float | None
) -> None:
    refusal = ""
    try:
        path = WaypointPath.build(points, LIMITS, start_speed, start_heading)
    except ValueError as exc:
        refusal = str(exc)
    if refusal:  # reversals and all-duplicate inputs are refused, by name
        assert "turns by" in refusal or "at least 2 distinct" in refusal
        return
    dt = 0.01
    prev = path.sample(0.0)
    assert prev.v <= start_speed + 1e-9
    if path.length_m > start_speed**2 / (2.0 * LIMITS.max_accel_mps2) + 0.1:
        assert prev.v == pytest.approx(start_speed)  # room to stop: the takeover is exact
    if start_heading is not None:
        assert wrap_angle(prev.theta - start_heading) == pytest.approx(0.0, abs=1e-9)
    end = path.end_pose
    # Until it could have braked from its start speed, a takeover keeps the deceleration
    # limit rather than the curvature caps (a documented trade-off).
    braking_s = start_speed / LIMITS.max_accel_mps2
    for t in np.arange(dt, path.duration_s + dt, dt).tolist():
        d = path.sample(t)
        assert abs(d.v - prev.v) <= LIMITS.max_accel_mps2 * dt * 1.001 + 1e-9
        assert d.v <= max(LIMITS.cruise_speed_mps, start_speed) + 1e-9
        if t > braking_s:
            yaw_step = abs(wrap_angle(d.theta - prev.theta))
            assert yaw_step <= LIMITS.max_yaw_rate_rad_s * dt * 1.01 + 1e-9
            assert abs(d.w) <= LIMITS.max_yaw_rate_rad_s * 1.001 + 1e-9
            assert abs(d.v * d.w) <= LIMITS.max_lateral_accel_mps2 * 1.001 + 1e-9
        prev = d
    assert (prev.x, prev.y, prev.v) == pytest.approx((end.x, end.y, 0.0), abs=1e-9)
    assert (end.x, end.y) == pytest.approx(points[-1], abs=1e-9)
