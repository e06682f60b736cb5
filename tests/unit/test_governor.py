"""The reference governor waits for a robot that falls behind, without speed steps."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.geometry import Pose
from neurotrack.governor import ReferenceGovernor
from neurotrack.waypoints import PathLimits, WaypointPath

LIMITS = PathLimits(cruise_speed_mps=1.0, max_accel_mps2=0.5, arrival_tolerance_m=0.2)
DT = 0.02

# (0,0) ------------------- (30,0)
#                              |
#                           (30,15)
POINTS = [[0.0, 0.0], [30.0, 0.0], [30.0, 15.0]]


@pytest.fixture(scope="module")
def path() -> WaypointPath:
    return WaypointPath.build(POINTS, LIMITS)


def _perfect_robot(governor: ReferenceGovernor, steps: int) -> list[float]:
    """A robot that sits exactly on the reference; returns the speeds."""
    d = governor.desired()
    speeds = []
    for _ in range(steps):
        d = governor.advance(DT, d.pose)
        speeds.append(d.v)
    return speeds


def test_a_robot_on_the_reference_gets_the_paths_own_timing(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=2.0)
    d = governor.desired()
    for k in range(1, 1200):
        d = governor.advance(DT, d.pose)
        expected = path.sample(k * DT)
        assert (d.x, d.y, d.v, d.w) == pytest.approx(
            (expected.x, expected.y, expected.v, expected.w), abs=1e-6
        )
    assert governor.rate == 1.0


def test_holds_the_reference_within_max_lead_of_a_stopped_robot(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=3.0)
    stuck = Pose(0.0, 0.0, 0.0)
    leads, speeds = [], []
    for _ in range(3000):  # 60 s: the unheld reference would be long gone
        d = governor.advance(DT, stuck)
        leads.append(governor.lead_m)
        speeds.append(d.v)
    assert max(leads) <= 3.0
    assert leads[-1] > 2.5  # it does go out towards the limit, then waits
    assert speeds[-1] < 1e-3
    assert not governor.done
    for a, b in itertools.pairwise(speeds):
        assert abs(b - a) / DT <= LIMITS.max_accel_mps2 * (1 + 1e-6)


def test_holds_a_robot_that_stops_mid_path_and_releases_when_it_catches_up(
    path: WaypointPath,
) -> None:
    governor = ReferenceGovernor(path, max_lead_m=2.0, slow_lead_m=1.0)
    d = governor.desired()
    for _ in range(500):  # 10 s of perfect tracking
        d = governor.advance(DT, d.pose)
    stopped_at = d.pose
    speeds = []
    for _ in range(1000):  # robot blocked for 20 s
        speeds.append(governor.advance(DT, stopped_at).v)
    assert governor.lead_m <= 2.0
    assert speeds[-1] < 1e-3
    # The robot drives on faster than cruise (as a tracker closing a gap does).
    robot = stopped_at
    for _ in range(400):
        d = governor.advance(DT, robot)
        robot = Pose(robot.x + 1.5 * DT, robot.y, 0.0)
        speeds.append(d.v)
        if governor.lead_m < 0.5:
            break
    assert governor.lead_m < 0.5
    for _ in range(200):
        d = governor.advance(DT, d.pose)
        speeds.append(d.v)
    assert governor.rate == pytest.approx(1.0)
    assert d.v == pytest.approx(path.speed_at_s(governor.s_m), rel=1e-6)
    for a, b in itertools.pairwise(speeds):
        assert abs(b - a) / DT <= LIMITS.max_accel_mps2 * (1 + 1e-6)


def test_scaled_yaw_rate_matches_the_scaled_speed_on_a_curve(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=1.5)
    d = governor.desired()
    for _ in range(1700):  # perfect tracking into the corner
        d = governor.advance(DT, d.pose)
    lagging = Pose(d.x - 0.8, d.y, d.theta)
    for _ in range(30):
        d = governor.advance(DT, lagging)
        kappa = path.curvature_at_s(governor.s_m)
        assert d.w == pytest.approx(d.v * kappa, abs=1e-9)
    assert governor.rate < 1.0


def test_done_only_when_the_reference_ends_and_the_robot_arrives(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=2.0)
    speeds = _perfect_robot(governor, int(path.duration_s / DT) + 50)
    assert speeds[-1] == 0.0
    end = path.end_pose
    arrived = governor.done
    assert arrived
    assert governor.progress == 1.0
    governor.advance(DT, Pose(end.x, end.y - 1.0, end.theta))
    moved_off = governor.done
    assert not moved_off
    assert governor.progress < 1.0


def test_a_robot_that_overran_the_end_is_done_where_it_stands(path: WaypointPath) -> None:
    # The daemon never reverses, so past the finish line (across the last heading) is
    # arrived, however far: ArduPilot's rule for a waypoint overrun. Short of it, not.
    governor = ReferenceGovernor(path, max_lead_m=2.0)
    _perfect_robot(governor, int(path.duration_s / DT) + 50)
    end = path.end_pose
    assert end.theta == pytest.approx(math.pi / 2)  # the last leg runs north
    governor.advance(DT, Pose(end.x + 0.1, end.y + 0.6, end.theta))
    assert governor.done
    governor.advance(DT, Pose(end.x + 0.1, end.y - 0.3, end.theta))
    assert not governor.done


def test_reset_from_restarts_at_rest_at_the_robots_closest_point(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=2.0)
    _perfect_robot(governor, int(10.0 / DT))  # ~9 m down the first leg, then a stop
    d = governor.reset_from(Pose(12.0, 0.4, 0.0))
    assert (d.x, d.y, d.v) == pytest.approx((12.0, 0.0, 0.0), abs=1e-9)
    speeds = _perfect_robot(governor, 400)
    assert speeds[-1] == pytest.approx(1.0, abs=1e-6)
    for a, b in zip([0.0, *speeds], speeds, strict=False):
        assert abs(b - a) / DT <= LIMITS.max_accel_mps2 * (1 + 1e-6)


# (0,4) ---- (4,4)     a closed square: it ends where it starts, at (0,0)
#   |          |
# (0,0) ---- (4,0)
SQUARE = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 0.0]]
# Poses of a rover at rest at the start, a few mm off (EKF noise); the ones west of
# (0,0) are nearer the last leg (x = 0) than the first (y = 0).
AT_START = [Pose(-0.004, 0.002, 0.0), Pose(0.003, -0.001, 0.0), Pose(-0.002, 0.003, 0.0)]


@pytest.mark.parametrize("side_m", [4.0, 1.0], ids=["4m", "1m-inside-the-window"])
def test_a_robot_at_the_start_of_a_closed_path_is_at_its_start_not_its_end(
    side_m: float,
) -> None:
    square = WaypointPath.build([[x * side_m / 4, y * side_m / 4] for x, y in SQUARE], LIMITS)
    governor = ReferenceGovernor(square, max_lead_m=2.0)
    for pose in AT_START:  # the first projection, then restarts after stops
        governor.advance(DT, pose)
        assert governor.robot_s_m < 0.01
        governor.reset_from(pose)
        assert governor.robot_s_m < 0.01
        assert governor.s_m < 0.01, "the reference restarts at the start"
    for _ in range(2000):  # 40 s at rest there: the reference waits, nothing completes
        governor.advance(DT, AT_START[0])
    assert governor.reached == 1
    assert governor.progress < 0.01
    assert not governor.done


def test_a_restart_beside_a_later_leg_stays_on_its_own_leg() -> None:
    # A lawnmower's rows 1 m apart; the robot stopped at (3, 0) on the first row and
    # came back (pushed, or re-localised) 0.6 m towards the second.
    #   (0,1) <----------- (6,1)
    #                        ^
    #   (0,0) -----------> (6,0)
    rows = WaypointPath.build([[0.0, 0.0], [6.0, 0.0], [6.0, 1.0], [0.0, 1.0]], LIMITS)
    governor = ReferenceGovernor(rows, max_lead_m=1.0)
    d = governor.desired()
    while governor.robot_s_m < 3.0:
        d = governor.advance(DT, d.pose)
    d = governor.reset_from(Pose(3.0, 0.6, 0.0))
    assert (d.x, d.y) == pytest.approx((3.0, 0.0), abs=0.05)
    assert governor.reached == 1  # (6, 0) is still ahead


def test_the_projection_never_jumps_past_a_waypoint_not_yet_reached() -> None:
    # A 1.5 m hairpin: at (2, 0.2) the robot is nearer the way back (y = 0.5) than the
    # way out (y = 0), and the way back is well inside the 5 m window.
    hairpin = WaypointPath.build([[0.0, 0.0], [3.0, 0.0], [3.0, 0.5], [0.0, 0.5]], LIMITS)
    governor = ReferenceGovernor(hairpin, max_lead_m=1.0)
    d = governor.desired()
    while governor.robot_s_m < 2.0:
        d = governor.advance(DT, d.pose)
    governor.advance(DT, Pose(2.0, 0.3, 0.0))
    assert governor.robot_s_m == pytest.approx(2.0, abs=0.05)
    assert governor.reached == 1
    while not governor.done:  # then on, waypoint after waypoint, to the end
        d = governor.advance(DT, d.pose)
    assert governor.reached == len(hairpin.waypoint_s)


def test_reached_waypoints_are_counted_in_order_and_never_uncounted(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=2.0)
    d = governor.desired()
    counts = []
    for _ in range(int(path.duration_s / DT) + 50):
        d = governor.advance(DT, d.pose)
        counts.append(governor.reached)
    assert counts == sorted(counts)
    assert counts[-1] == len(path.waypoint_s)
    governor.advance(DT, Pose(0.0, 0.0, 0.0))  # back at the start (a glitch)
    assert governor.reached == len(path.waypoint_s)


def test_robot_projection_stays_on_its_leg_where_the_path_crosses() -> None:
    #   (0,0) -----x------ (10,0)     the last leg comes back down through x = (5, 0)
    #              |         |
    #            (5,5) --- (10,5)
    crossing = WaypointPath.build([[0, 0], [10, 0], [10, 5], [5, 5], [5, -5]], LIMITS)
    governor = ReferenceGovernor(crossing, max_lead_m=2.0)
    d = governor.desired()
    for _ in range(int(crossing.duration_s / DT) + 50):
        d = governor.advance(DT, d.pose)
        assert governor.lead_m == pytest.approx(0.0, abs=0.05)
    assert governor.done


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_lead_m": 0.0}, "max_lead_m"),
        ({"max_lead_m": math.nan}, "max_lead_m"),
        ({"max_lead_m": 2.0, "slow_lead_m": 2.0}, "slow_lead_m"),
        ({"max_lead_m": 2.0, "slow_lead_m": -1.0}, "slow_lead_m"),
        ({"max_lead_m": 2.0, "window_m": 0.0}, "window_m"),
    ],
)
def test_bad_settings_are_rejected_naming_them(
    path: WaypointPath, kwargs: dict[str, float], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        ReferenceGovernor(path, **kwargs)


def test_bad_step_inputs_are_rejected(path: WaypointPath) -> None:
    governor = ReferenceGovernor(path, max_lead_m=2.0)
    with pytest.raises(ValueError, match="dt"):
        governor.advance(-0.1, Pose(0, 0, 0))
    with pytest.raises(ValueError, match="finite"):
        governor.advance(DT, Pose(math.nan, 0, 0))
    assert governor.s_m == 0.0


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 1.2), min_size=5, max_size=30), st.floats(0.5, 3.0))
def test_lead_and_speed_steps_stay_bounded_whatever_the_robot_does(
    speeds: list[float], max_lead: float
) -> None:
    """A robot on the path moving at random speeds, stops included (1 s per speed)."""
    path = WaypointPath.build(POINTS, LIMITS)
    governor = ReferenceGovernor(path, max_lead_m=max_lead)
    s_robot, last_v = 0.0, 0.0
    for speed in speeds:
        for _ in range(int(1.0 / DT)):
            d = path.sample_at_s(s_robot)
            desired = governor.advance(DT, d.pose)
            assert governor.lead_m <= max_lead + 0.005
            assert abs(desired.v - last_v) <= LIMITS.max_accel_mps2 * DT * (1 + 1e-6)
            assert desired.v <= path.speed_at_s(governor.s_m) + 1e-9
            last_v = desired.v
            s_robot = min(s_robot + speed * DT, path.length_m)


def _top_speed_with_rover_lagging(cruise_mps: float, max_lead_m: float,
                                  lag_m: float = 0.2) -> float:
    """The fastest reference speed on a 100 m straight, the rover lag_m behind the
    last reference point (so lag_m + v dt behind the new one)."""
    from neurotrack.waypoints import PathLimits, WaypointPath

    limits = PathLimits(cruise_speed_mps=cruise_mps, max_accel_mps2=0.5)
    path = WaypointPath.build([(0.0, 0.0), (100.0, 0.0)], limits)
    gov = ReferenceGovernor(path, max_lead_m)
    top, desired = 0.0, gov.desired()
    for _ in range(3000):  # 60 s at 50 Hz
        desired = gov.advance(0.02, Pose(max(desired.x - lag_m, 0.0), 0.0, 0.0))
        top = max(top, desired.v)
    return top


def test_the_braking_curve_caps_the_cruise_at_the_reachable_speed_it_names() -> None:
    from neurotrack.governor import lead_needed_m, reachable_speed_mps

    capped = _top_speed_with_rover_lagging(2.0, 1.0)
    assert capped == pytest.approx(reachable_speed_mps(0.5, 1.0), abs=0.03)
    assert capped < 0.9  # the 2.0 m/s asked for is never reached
    lead = lead_needed_m(2.0, 0.5)  # (the rover is one step further behind than lag_m)
    assert _top_speed_with_rover_lagging(2.0, lead, lag_m=0.15) == pytest.approx(2.0, abs=1e-6)
