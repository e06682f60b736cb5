"""A path from rest whose first leg is not ahead of the rover (issue 8 item 7).

The start-up turn rejoins the first leg: from a second virtual corner on the line
from the rover to the first waypoint the path runs *on* that line, instead of
cutting diagonally from a corner ahead of the rover to the waypoint (which kept the
rover off the mission's leg for its whole length: 0.29 m cross-track RMS on
ArduPilot's SITL for a leg 90 degrees to the right).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from neurotrack.geometry import wrap_angle
from neurotrack.link.ardupilot import steering_from_servo_functions
from neurotrack.path_geometry import PLAIN_START_OFFSET_M
from neurotrack.waypoints import PathLimits, WaypointPath

LIMITS = PathLimits(cruise_speed_mps=0.8, max_accel_mps2=0.5, max_lateral_accel_mps2=0.5,
                    max_yaw_rate_rad_s=0.8, turn_radius_m=0.7)
SQUARE_EAST = [(0.0, 0.0), (20.0, 0.0), (20.0, -20.0)]


def _track(path: WaypointPath, until_s: float, step_m: float = 0.01) -> np.ndarray:
    return np.array([path.geometry_at_s(s)[:3] for s in np.arange(0.0, until_s, step_m)])


@pytest.mark.parametrize("heading_deg", [90.0, 60.0, -45.0, -90.0])
def test_a_start_off_the_first_leg_rejoins_the_leg_within_a_few_turn_radii(
        heading_deg: float) -> None:
    path = WaypointPath.build(SQUARE_EAST, LIMITS, 0.0, math.radians(heading_deg))
    r = LIMITS.turn_radius_m
    xs, ys, th = _track(path, path.waypoint_s[1] - 1.0).T
    assert th[0] == pytest.approx(math.radians(heading_deg))  # leaves along the rover
    off = np.abs(ys) > 1e-6
    rejoined_x = float(xs[off].max())
    assert rejoined_x <= 4.0 * r  # on the leg from here on, to the first waypoint
    assert float(np.abs(ys).max()) <= 1.8 * r
    assert np.all(np.abs(ys[xs > rejoined_x]) <= 1e-6)
    assert np.all(np.abs([wrap_angle(t) for t in th[xs > rejoined_x + 0.01]]) < 1e-6)


@pytest.mark.parametrize(("heading_deg", "radius_m"), [
    (30.0, None), (10.0, None), (-10.0, None),
    (90.0, 0.1), (60.0, 0.1), (10.0, 0.1), (-45.0, 0.1), (-90.0, 0.1)])
def test_a_start_whose_plain_turn_ends_near_the_leg_turns_one_way_without_an_s(
        heading_deg: float, radius_m: float | None) -> None:
    """A shallow start, or one nearly in place (a skid's 0.1 m): its one corner ends
    within PLAIN_START_OFFSET_M of the leg's line, and the diagonal from there to the
    first waypoint is nearer; an S back onto the leg would reverse the yaw rate."""
    limits = dataclasses.replace(LIMITS, start_turn_radius_m=radius_m)
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(heading_deg))
    _, ys, th = _track(path, path.waypoint_s[1] - 1.0).T
    assert th[0] == pytest.approx(math.radians(heading_deg))
    assert float(np.abs(ys).max()) <= PLAIN_START_OFFSET_M
    curvature = np.array([path.geometry_at_s(s)[3] for s in np.arange(0.0, 5.0, 0.005)])
    assert np.all(curvature * math.copysign(1.0, -heading_deg) >= -1e-9)  # one way only


@pytest.mark.parametrize("heading_deg", [180.0, 177.7, -177.7, 150.0, -150.0, 120.0, -110.0])
def test_a_start_with_the_first_leg_behind_loops_forward_and_rejoins_the_leg(
        heading_deg: float) -> None:
    """Over 100 deg off (the first leg behind the rover): two corners past the leg's
    direction and one back, so the path is on the leg from then on. Before, two 90 deg
    corners and a diagonal to the first waypoint kept it off the leg for the whole leg
    (0.87 m RMS from square_south's legs for ArduPilot's car, 0.61 m now)."""
    limits = dataclasses.replace(LIMITS, start_turn_radius_m=1.0)
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(heading_deg))
    xs, ys, th = _track(path, path.waypoint_s[1] - 1.0).T
    assert th[0] == pytest.approx(math.radians(heading_deg))
    off = np.abs(ys) > 1e-6
    rejoined = int(np.nonzero(off)[0].max()) + 1
    assert xs[rejoined] <= 8.0  # on the leg from here on, to the first waypoint
    assert np.all(np.abs(ys[rejoined:]) <= 1e-6)
    assert float(np.abs(ys).max()) <= 3.0  # the loop: at most 3 radii out
    curvature = [abs(path.geometry_at_s(s)[3]) for s in np.arange(0.0, 12.0, 0.005)]
    assert max(curvature) <= 1.0 + 1e-6  # never tighter than the start turn


def test_the_rejoining_start_stays_nearer_the_first_leg_than_the_diagonal_one_did() -> None:
    """Time-weighted squared distance from the first leg (what cross-track RMS adds up)
    over the first leg, at the default corner radius: 8.4 m^2 s diagonally, 3.8 with
    the symmetric S (150 deg out, 60 back), 1.2 with the turn from rest's short entry
    and 45 deg back."""
    path = WaypointPath.build(SQUARE_EAST, LIMITS, 0.0, math.radians(90.0))
    end_t = path.time_at_s(path.waypoint_s[1])
    ts = np.arange(0.0, end_t, 0.01)
    sq = [path.geometry_at_s(path.timing(t)[0])[1] ** 2 for t in ts
          if path.geometry_at_s(path.timing(t)[0])[0] < 19.0]
    assert sum(sq) * 0.01 < 1.5


def _start_excursion_m2s(heading_deg: float, radius_m: float) -> float:
    """Squared distance from the first leg over time, until 19 m along it."""
    limits = dataclasses.replace(LIMITS, start_turn_radius_m=radius_m)
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(heading_deg))
    states = [path.sample(float(t)) for t in np.arange(0.0, 25.0, 0.01)]
    return sum(q.y * q.y for q in states if q.x < 19.0) * 0.01


@pytest.mark.parametrize("heading_deg", [85.0, 87.7, 92.3, 95.0])
def test_a_start_a_few_degrees_off_square_gets_the_same_compact_s(heading_deg: float) -> None:
    """The EKF's heading at rest is never exactly 90 deg off the leg: ArduPilot's SITL car
    stood at 87.7 deg, where the S once fell back to the symmetric fillet (1.53 m out
    from the leg instead of 1.12 m, 0.30 m cross-track RMS on the square instead of 0.22)."""
    square = _start_excursion_m2s(90.0, 1.0)
    assert _start_excursion_m2s(heading_deg, 1.0) <= 1.25 * square


@pytest.mark.parametrize("radius_m", [0.7, 1.0, 1.3])
@pytest.mark.parametrize("heading_deg", [90.0, -90.0, 135.0])
def test_a_turn_from_rest_reaches_its_full_curvature_within_a_third_of_its_radius(
        radius_m: float, heading_deg: float) -> None:
    """The start's first fillet enters along a short clothoid (REST_ENTRY_SHARE),
    where the ramp from rest keeps the yaw rate low (a 90 deg start: 0.35 radius; the
    symmetric fillet's entry was 0.79 radius long)."""
    limits = dataclasses.replace(LIMITS, start_turn_radius_m=radius_m)
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(heading_deg))
    curvature = [abs(path.geometry_at_s(s)[3]) for s in np.arange(0.0, 0.35 * radius_m, 0.001)]
    assert max(curvature) == pytest.approx(1.0 / radius_m)


@pytest.mark.parametrize("radius_m", [0.7, 1.0, 1.3])
@pytest.mark.parametrize("heading_deg", [90.0, 45.0, -90.0, 135.0])
def test_a_start_s_yaw_rate_changes_under_the_default_yaw_acceleration_limit(
        radius_m: float, heading_deg: float) -> None:
    """Not claimed for a shallow S (10 deg off: 4.2-8.6 rad/s^2 at these radii, with or
    without the short entry, which it does not get: it runs straight first)."""
    limits = dataclasses.replace(LIMITS, start_turn_radius_m=radius_m)
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(heading_deg))
    w = np.array([path.sample(float(t)).w for t in np.arange(0.0, 20.0, 0.01)])
    assert float(np.abs(np.diff(w)).max()) / 0.01 < 3.0  # limits.max_yaw_accel_rad_s2


def test_start_turn_radius_must_be_positive() -> None:
    with pytest.raises(ValueError, match="start_turn_radius_m must be finite and > 0"):
        PathLimits(start_turn_radius_m=0.0)


@pytest.mark.parametrize(("functions", "kind"), [
    ({"SERVO1_FUNCTION": 26.0, "SERVO3_FUNCTION": 70.0}, "car"),
    ({"SERVO1_FUNCTION": 73.0, "SERVO3_FUNCTION": 74.0}, "skid"),
    ({"SERVO1_FUNCTION": 74.0, "SERVO3_FUNCTION": 26.0}, "skid"),
    ({"SERVO1_FUNCTION": 1.0, "SERVO3_FUNCTION": 0.0}, None),
    ({"SERVO1_FUNCTION": math.nan}, None),
])
def test_servo_functions_tell_a_car_from_a_skid(functions: dict[str, float],
                                                kind: str | None) -> None:
    assert steering_from_servo_functions(functions) == kind


@pytest.mark.parametrize(("steering", "radius_m"), [(None, 1.0), ("car", 1.0), ("skid", 0.1)])
def test_the_daemon_s_start_up_turn_is_tight_only_for_a_rover_that_turns_in_place(
        steering: str | None, radius_m: float) -> None:
    from neurotrack.service.control.reference import MissionReference

    from neurotrack.geometry import Pose

    corners = dataclasses.replace(LIMITS, turn_radius_m=1.0)  # the start's is its own
    ref = MissionReference(corners, max_lead_m=1.0)
    ref.steering = steering
    ref.set_mission(SQUARE_EAST[1:], 0, keep_driving=False)
    assert ref.begin(Pose(0.0, 0.0, math.radians(90.0)), resume=False) is None
    gov = ref.governor
    assert gov is not None
    expected = WaypointPath.build(
        SQUARE_EAST, dataclasses.replace(corners, start_turn_radius_m=radius_m), 0.0,
        math.radians(90.0))
    assert gov.path.waypoint_s == pytest.approx(expected.waypoint_s)


def test_a_first_waypoint_under_the_rover_is_reached_not_driven_to() -> None:
    """A mission that starts at home, the rover's pose 4 mm off it: no loop, no spin."""
    from neurotrack.service.control.reference import MissionReference

    from neurotrack.geometry import Pose

    ref = MissionReference(LIMITS, max_lead_m=1.0)
    ref.set_mission([(0.0, 0.0), (20.0, 0.0), (20.0, -20.0)], 0, keep_driving=False)
    assert ref.begin(Pose(0.003, -0.003, math.radians(90.0)), resume=False) is None
    gov = ref.governor
    assert gov is not None
    assert ref.waypoint_index == 1  # driving to the second; the first counts as reached
    assert ref.reached_index == 0
    home_loop = WaypointPath.build([(0.003, -0.003), (0.0, 0.0), (20.0, 0.0), (20.0, -20.0)],
                                   LIMITS, 0.0, math.radians(90.0))

    def sharpest(path: WaypointPath) -> float:  # the tightest curvature of the first 5 m
        return max(abs(path.geometry_at_s(s)[3]) for s in np.arange(0.0, 5.0, 0.001))

    # Driven to, the 4 mm leg would be a turn on the spot (a car cannot; a skid spins).
    assert sharpest(home_loop) > 100.0
    # A car's S onto the leg to (20, 0): its start turn is CAR_START_TURN_RADIUS_M, or
    # the corners' radius where that is tighter (LIMITS: 0.7 m).
    assert sharpest(gov.path) <= 1.0 / 0.7 + 1e-6


def test_a_first_waypoint_further_than_its_radius_or_with_a_hold_is_driven_to() -> None:
    from neurotrack.service.control.reference import MissionReference

    from neurotrack.geometry import Pose
    from neurotrack.waypoints import WaypointOptions

    for start, options in (((0.5, 0.0), None),
                           ((0.0, 0.0), [WaypointOptions(hold_s=2.0), WaypointOptions()])):
        ref = MissionReference(LIMITS, max_lead_m=1.0)
        ref.set_mission([start, (20.0, 0.0)], 0, keep_driving=False, options=options)
        assert ref.begin(Pose(0.003, 0.0, 0.0), resume=False) is None
        assert ref.waypoint_index == 0


def test_a_first_waypoint_the_start_up_turn_cannot_turn_from_is_refused_naming_the_turn() -> None:
    """A first waypoint 1 m behind the rover, then a leg 119 deg off: after the forward
    U-turn the path would reverse on itself there. Refused (as every such corner is),
    and the error says the start-up turn is how the path got there."""
    limits = dataclasses.replace(LIMITS, start_turn_radius_m=1.0)
    second = math.radians(-90.0 - 118.7)
    points = [(0.0, 0.0), (0.0, -1.0),
              (10.0 * math.cos(second), -1.0 + 10.0 * math.sin(second))]
    with pytest.raises(ValueError, match=r"at waypoint 1 \(reached from the start-up turn\)"):
        WaypointPath.build(points, limits, 0.0, math.radians(90.0))
