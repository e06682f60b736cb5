"""A car with its first waypoint behind it backs up along an arc, then rejoins the leg.

The pure plan (``neurotrack/reverse_start.py``), the reference that drives it
(``service/control/reference.py``) and the tracker on the virtual forward rover, closed
round the simulator's car plant (no turn in place). Fake clock, no sockets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from neurotrack.service.config import load_config
from neurotrack.service.control.compose import path_limits_of, tracker_of
from neurotrack.service.control.reference import (
    REVERSE_SPEED_MPS,
    MissionReference,
)
from neurotrack.sim.plant import Plant, PlantConfig, Steering

from neurotrack.geometry import Command, Pose, wrap_angle
from neurotrack.reverse_start import ReverseArc, plan_reverse_start
from neurotrack.rover import RoverLimits, RoverParams

NORTH = Pose(0.0, 0.0, math.pi / 2)
SOUTH_LEG = [(0.0, -20.0), (-20.0, -20.0), (-20.0, 0.0), (0.0, 0.0)]  # square_south, home dropped


def _plan(target: tuple[float, float], pose: Pose = NORTH) -> ReverseArc | None:
    return plan_reverse_start(pose, target, 1.2, 0.4, 0.5)


@pytest.mark.parametrize("bearing_deg", [0.0, 45.0, 99.0, -99.0, 90.0])
def test_a_first_waypoint_within_100_degrees_of_the_heading_needs_no_backing_up(
        bearing_deg: float) -> None:
    b = math.radians(90.0 + bearing_deg)
    assert _plan((20.0 * math.cos(b), 20.0 * math.sin(b))) is None


def test_a_waypoint_behind_but_within_three_radii_needs_no_backing_up() -> None:
    assert _plan((0.0, -3.5)) is None  # 3 x 1.2 = 3.6 m
    assert _plan((0.0, -3.7)) is not None


@pytest.mark.parametrize("bearing_deg", [180.0, 150.0, -150.0, 101.0, -120.0])
def test_backing_up_turns_the_heading_towards_the_waypoint_to_a_right_angle_off_it(
        bearing_deg: float) -> None:
    b = math.radians(90.0 + bearing_deg)
    target = (20.0 * math.cos(b), 20.0 * math.sin(b))
    arc = _plan(target)
    assert arc is not None
    delta = wrap_angle(b - NORTH.theta)
    turned = arc.curvature * arc.length_m
    assert math.copysign(1.0, turned) == math.copysign(1.0, delta)  # the waypoint's side
    assert abs(turned) == pytest.approx(abs(delta) - math.pi / 2)
    end = arc.end_pose
    bearing_from_end = math.atan2(target[1] - end.y, target[0] - end.x)
    # It ends facing the leg's side: the waypoint is at most about a right angle off.
    assert abs(wrap_angle(bearing_from_end - end.theta)) < math.radians(95.0)
    assert 1.0 / abs(arc.curvature) == 1.2


def test_straight_behind_it_ends_one_radius_off_the_leg_facing_it() -> None:
    arc = _plan((0.0, -20.0))
    assert arc is not None
    end = arc.end_pose
    assert (end.x, end.y) == pytest.approx((1.2, -1.2))  # delta = +pi: counter-clockwise
    assert wrap_angle(end.theta - math.pi) == pytest.approx(0.0, abs=1e-12)  # facing west


def test_the_profile_is_rest_to_rest_within_its_speed_and_acceleration() -> None:
    arc = _plan((0.0, -20.0))
    assert arc is not None
    t = np.arange(0.0, arc.duration_s + 0.5, 0.001)
    states = [arc.desired_at(float(k)) for k in t]
    v = np.array([d.v for d, _ in states])
    assert v[0] == 0.0
    assert v[-1] == 0.0
    assert v.max() == pytest.approx(0.4)
    assert np.all(v >= 0.0)  # the virtual rover drives forwards
    assert np.abs(np.diff(v) / 0.001).max() <= 0.5 + 1e-6
    # Kinematics of the virtual rover: position moves along its heading at v, heading at w.
    x = np.array([d.x for d, _ in states])
    y = np.array([d.y for d, _ in states])
    psi = np.unwrap([d.theta for d, _ in states])
    w = np.array([d.w for d, _ in states])
    assert np.diff(x) / 0.001 == pytest.approx((v[:-1] * np.cos(psi[:-1])), abs=2e-3)
    assert np.diff(y) / 0.001 == pytest.approx((v[:-1] * np.sin(psi[:-1])), abs=2e-3)
    assert np.diff(psi) / 0.001 == pytest.approx(w[:-1], abs=2e-3)
    assert (x[-1], y[-1]) == pytest.approx((arc.end_pose.x, arc.end_pose.y))


@pytest.mark.parametrize(("field_name", "value"), [
    ("radius_m", 0.0), ("speed_mps", math.nan), ("accel_mps2", -1.0)])
def test_a_bad_reverse_setting_is_refused_naming_it(field_name: str, value: float) -> None:
    kw = {"radius_m": 1.2, "speed_mps": 0.4, "accel_mps2": 0.5, field_name: value}
    with pytest.raises(ValueError, match=field_name):
        plan_reverse_start(NORTH, (0.0, -20.0), **kw)


# -- the reference ---------------------------------------------------------------------


def _reference(steering: str | None = "car", reverse_start: bool = True) -> MissionReference:
    ref = MissionReference(path_limits_of(load_config()), 1.0, reverse_start=reverse_start)
    ref.steering = steering
    ref.set_mission(SOUTH_LEG, 0, keep_driving=False)
    return ref


def test_a_car_facing_away_from_its_first_leg_backs_up_before_any_path() -> None:
    ref = _reference()
    assert ref.begin(NORTH, resume=False) is None
    assert ref.reversing
    assert ref.has_path
    assert ref.governor is None
    step = ref.advance(0.02, NORTH)
    assert step is not None
    assert step.reverse
    assert not step.done
    # The virtual rover faces the way it moves: the rover's heading + pi.
    assert wrap_angle(step.desired.theta - (NORTH.theta + math.pi)) == pytest.approx(0.0)
    assert step.desired.v >= 0.0


@pytest.mark.parametrize(("steering", "reverse_start"), [("skid", True), ("car", False)])
def test_a_skid_or_reverse_start_off_builds_its_path_at_once(
        steering: str, reverse_start: bool) -> None:
    ref = _reference(steering, reverse_start)
    assert ref.begin(NORTH, resume=False) is None
    assert not ref.reversing
    assert ref.governor is not None


def test_after_backing_up_the_path_rejoins_the_leg_from_the_start_not_a_diagonal() -> None:
    ref = _reference()
    assert ref.begin(NORTH, resume=False) is None
    arc = ref._reversing.arc  # type: ignore[union-attr]
    end = arc.end_pose
    t = 0.0
    while ref.advance(0.02, NORTH) is not None:  # the arc's time runs on the ticks
        t += 0.02
    assert t == pytest.approx(arc.duration_s, abs=0.03)
    assert not ref.reversing
    assert not ref.has_path  # zero until the path from rest
    assert ref.take_over(end, 0.0) is None
    gov = ref.governor
    assert gov is not None
    # One corner onto the leg from where it backed up from (x = 0), then along it: on
    # the leg from 3 m to 9 m down it (the diagonal to (0, -20) was 1 m off at 3 m).
    along = [gov.path.geometry_at_s(float(s)) for s in np.arange(0.0, 12.0, 0.05)]
    assert max(abs(x) for x, y, _, _ in along if -9.0 < y < -3.0) < 0.02
    assert min(y for _, y, _, _ in along[:80]) < -3.0  # there within 4 m of path
    assert ref.waypoint_index == 0  # still driving to the first waypoint
    assert ref.take_over(end, 0.0) is None
    assert ref.governor is gov  # once


def test_a_new_mission_or_a_stop_ends_the_backing_up() -> None:
    ref = _reference()
    ref.begin(NORTH, resume=False)
    ref.drop_request()
    assert not ref.reversing
    ref.begin(NORTH, resume=False)
    ref.set_mission(SOUTH_LEG, 0, keep_driving=True)
    assert not ref.reversing


# -- closed loop: the daemon's tracker on the simulator's car -----------------------


def test_the_tracker_backs_a_car_along_the_arc_on_the_virtual_rover() -> None:
    """The stock tracker, fed the flipped pose, its speed negated: a car that cannot turn
    in place follows the arc backwards and ends where the plan does."""
    ref = _reference()
    ref.begin(NORTH, resume=False)
    arc = ref._reversing.arc  # type: ignore[union-attr]
    tracker = tracker_of(load_config())
    plant = Plant(PlantConfig(RoverParams(lag_k=10.0, limits=RoverLimits(2.0, 1.0, 1.5, 3.0)),
                              start=NORTH, steering=Steering("car")))
    plant.set_armed(True)
    dt, t = 0.02, 0.0
    worst = 0.0
    while True:
        s = plant.state
        pose = Pose(s.x, s.y, s.theta)
        step = ref.advance(dt, pose)
        if step is None:
            break
        seen = Pose(pose.x, pose.y, wrap_angle(pose.theta + math.pi))
        wanted = tracker.step(seen, step.desired, dt)
        cmd = Command(-max(wanted.v, 0.0), wanted.w)
        assert cmd.v <= 0.0
        worst = max(worst, step.cross_track_m)
        plant.command(cmd, t)
        t += dt
        plant.advance_to(t)
    end = plant.state
    assert math.hypot(end.x - arc.end_pose.x, end.y - arc.end_pose.y) < 0.15
    assert abs(wrap_angle(end.theta - arc.end_pose.theta)) < math.radians(10.0)
    assert worst < 0.1
    assert abs(end.v) < REVERSE_SPEED_MPS


def test_the_control_loop_sends_reverse_and_logs_the_turned_round_rover_s_errors() -> None:
    from neurotrack.service.control.scheduler import TickTiming
    from neurotrack.service.daemon import build_control
    from neurotrack.service.transports.base import PoseSample, VehicleStatus

    loop = build_control(load_config(None, {"limits.steering": "car"}))
    loop.set_mission(SOUTH_LEG, 0, None, None)
    loop.on_vehicle(VehicleStatus(guided=False, armed=True, mode_name="MANUAL", stamp_s=0.0))
    loop.on_vehicle(VehicleStatus(guided=True, armed=True, mode_name="GUIDED", stamp_s=0.0))
    records = []
    for k in range(60):  # 1.2 s at 50 Hz, the rover standing where it started
        loop.on_pose(PoseSample(NORTH, stamp_s=0.02 * k))
        records.append(loop.tick(TickTiming(index=k, deadline_s=0.02 * k, now_s=0.02 * k,
                                            jitter_s=0.0, missed=0, dt_s=0.02)))
    assert loop.reference.reversing
    commands = [r.command.v for r in records if r.state == "tracking"]
    assert min(commands) < -0.05  # backing up
    assert max(commands) <= 0.0  # never forwards
    errors = [r.error for r in records if r.error is not None]
    assert errors
    # The virtual rover's (the arc turns away from the standing rover), not ~pi.
    assert max(abs(e.e_theta) for e in errors) < 0.5
