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
from neurotrack.waypoints import PathLimits, WaypointPath

LIMITS = PathLimits(cruise_speed_mps=0.8, max_accel_mps2=0.5, max_lateral_accel_mps2=0.5,
                    max_yaw_rate_rad_s=0.8, turn_radius_m=0.7)
SQUARE_EAST = [(0.0, 0.0), (20.0, 0.0), (20.0, -20.0)]


def _track(path: WaypointPath, until_s: float, step_m: float = 0.01) -> np.ndarray:
    return np.array([path.geometry_at_s(s)[:3] for s in np.arange(0.0, until_s, step_m)])


@pytest.mark.parametrize("heading_deg", [90.0, 60.0, 30.0, 10.0, -45.0, -90.0])
@pytest.mark.parametrize("radius_m", [None, 0.1])
def test_a_start_off_the_first_leg_rejoins_the_leg_within_a_few_turn_radii(
        heading_deg: float, radius_m: float | None) -> None:
    limits = PathLimits(**{**{f: getattr(LIMITS, f) for f in LIMITS.__slots__},
                           "start_turn_radius_m": radius_m})
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(heading_deg))
    r = 0.7 if radius_m is None else radius_m
    xs, ys, th = _track(path, path.waypoint_s[1] - 1.0).T
    assert th[0] == pytest.approx(math.radians(heading_deg))  # leaves along the rover
    off = np.abs(ys) > 1e-6
    rejoined_x = float(xs[off].max()) if off.any() else 0.0
    assert rejoined_x <= 4.0 * r  # on the leg from here on, to the first waypoint
    assert float(np.abs(ys).max()) <= 1.8 * r
    assert np.all(np.abs(ys[xs > rejoined_x]) <= 1e-6)
    assert np.all(np.abs([wrap_angle(t) for t in th[xs > rejoined_x + 0.01]]) < 1e-6)


def test_the_rejoining_start_stays_nearer_the_first_leg_than_the_diagonal_one_did() -> None:
    """Time-weighted squared distance from the first leg (what cross-track RMS adds up)
    over the first leg, at the default corner radius: 8.4 m^2 s before, 3.8 now."""
    path = WaypointPath.build(SQUARE_EAST, LIMITS, 0.0, math.radians(90.0))
    end_t = path.time_at_s(path.waypoint_s[1])
    ts = np.arange(0.0, end_t, 0.01)
    sq = [path.geometry_at_s(path.timing(t)[0])[1] ** 2 for t in ts
          if path.geometry_at_s(path.timing(t)[0])[0] < 19.0]
    assert sum(sq) * 0.01 < 4.5


def test_a_skid_start_radius_keeps_the_start_close_to_a_turn_in_place() -> None:
    limits = PathLimits(**{**{f: getattr(LIMITS, f) for f in LIMITS.__slots__},
                           "start_turn_radius_m": 0.1})
    path = WaypointPath.build(SQUARE_EAST, limits, 0.0, math.radians(90.0))
    xs, ys, _ = _track(path, 3.0).T
    assert float(np.hypot(xs, ys)[np.abs(ys) > 1e-6].max()) < 0.5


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
