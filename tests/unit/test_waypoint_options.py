"""Waypoint options: stops with holds, acceptance radii and per-leg speeds.

The path stops exactly at a hold waypoint and leaves along its arrival heading;
the governor keeps the reference there until the robot has reached it and the
hold is served; an acceptance radius decides when a waypoint counts as reached;
a leg's own cruise speed holds on that leg, changed within the acceleration limit.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.geometry import Pose, wrap_angle
from neurotrack.governor import ReferenceGovernor
from neurotrack.waypoints import PathLimits, WaypointOptions, WaypointPath, path_nodes

LIMITS = PathLimits(cruise_speed_mps=1.0, max_accel_mps2=0.5, max_lateral_accel_mps2=0.8,
                    max_yaw_rate_rad_s=0.9, turn_radius_m=0.7, arrival_tolerance_m=0.3)
DT = 0.02
PLAIN = WaypointOptions()

#  (0,0) ---> (10,0) hold 5 s ---> (10,10)
L_SHAPE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]


def _rows(path: WaypointPath, dt: float = 0.002) -> list[tuple[float, ...]]:
    rows = []
    for t in np.arange(0.0, path.duration_s + dt, dt).tolist():
        d = path.sample(t)
        rows.append((t, d.x, d.y, d.theta, d.v, d.w))
    return rows


def _drive_on_reference(gov: ReferenceGovernor, steps: int) -> list[tuple[float, float, float]]:
    """A robot that sits on the reference: (time, reference speed, arc length) per step."""
    d = gov.desired()
    out = []
    for k in range(steps):
        d = gov.advance(DT, d.pose)
        out.append(((k + 1) * DT, d.v, gov.s_m))
    return out


def test_options_that_ask_for_nothing_give_the_same_path_as_none() -> None:
    bare = WaypointPath.build(L_SHAPE, LIMITS)
    plain = WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN] * 3)
    assert plain.duration_s == bare.duration_s
    for t in np.linspace(0.0, bare.duration_s, 97).tolist():
        assert plain.sample(t) == bare.sample(t)


def test_a_hold_waypoint_is_passed_exactly_and_at_rest() -> None:
    path = WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN, WaypointOptions(hold_s=5.0), PLAIN])
    s_stop = path.waypoint_s[1]
    x, y, heading, _ = path.geometry_at_s(s_stop)
    assert math.hypot(x - 10.0, y - 0.0) < 1e-9  # through the point, no fillet
    assert heading == pytest.approx(0.0, abs=1e-9)  # arriving along the first leg
    assert path.speed_at_s(s_stop) == 0.0
    assert path.waypoint_hold_s == (0.0, 5.0, 0.0)
    # Without the hold the fillet keeps it moving and passes inside the corner.
    corner = WaypointPath.build(L_SHAPE, LIMITS)
    cx, cy, _, _ = corner.geometry_at_s(corner.waypoint_s[1])
    assert math.hypot(cx - 10.0, cy) > 0.1
    assert corner.speed_at_s(corner.waypoint_s[1]) > 0.3


def test_a_path_with_a_stop_stays_smooth_and_within_every_limit() -> None:
    path = WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN, WaypointOptions(hold_s=2.0), PLAIN])
    rows = _rows(path)
    dt = rows[1][0] - rows[0][0]
    for a, b in itertools.pairwise(rows):
        assert abs(wrap_angle(b[3] - a[3])) <= LIMITS.max_yaw_rate_rad_s * dt * 1.01 + 1e-9
        assert abs(b[4] - a[4]) / dt <= LIMITS.max_accel_mps2 * 1.001 + 1e-9
        assert abs(b[5] - a[5]) < 0.02  # no yaw-rate steps
    for _, _, _, _, v, w in rows:
        assert 0.0 <= v <= LIMITS.cruise_speed_mps + 1e-9
        assert abs(w) <= LIMITS.max_yaw_rate_rad_s * 1.001
    end = path.end_pose
    assert math.hypot(end.x - 10.0, end.y - 10.0) < 1e-9


def test_a_stop_can_turn_back_the_way_it_came_which_a_fillet_cannot() -> None:
    #  (0,0) ---> (10,0) and back to (0,0.5): a 177 deg turn
    out_and_back = [[0.0, 0.0], [10.0, 0.0], [0.0, 0.5]]
    with pytest.raises(ValueError, match="more than 170 deg"):
        WaypointPath.build(out_and_back, LIMITS)
    path = WaypointPath.build(out_and_back, LIMITS,
                              options=[PLAIN, WaypointOptions(hold_s=1.0), PLAIN])
    assert path.speed_at_s(path.waypoint_s[1]) == 0.0
    assert math.hypot(path.end_pose.x, path.end_pose.y - 0.5) < 1e-9


def test_the_governor_waits_the_hold_at_the_stop_then_goes_on() -> None:
    path = WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN, WaypointOptions(hold_s=5.0), PLAIN])
    gov = ReferenceGovernor(path, max_lead_m=1.0)
    s_stop = path.waypoint_s[1]
    trace = _drive_on_reference(gov, int((path.duration_s + 10.0) / DT))
    at_stop = [t for t, v, s in trace if abs(s - s_stop) < 1e-9 and v == 0.0]
    # The reference rests at the stop for the hold (one step of slack at each end).
    assert 5.0 - DT <= at_stop[-1] - at_stop[0] <= 5.0 + 2 * DT
    assert trace[-1][2] == pytest.approx(path.length_m)  # and then finishes the path
    assert gov.done


def test_the_hold_counts_from_when_the_robot_reaches_the_waypoint() -> None:
    path = WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN, WaypointOptions(hold_s=3.0), PLAIN])
    gov = ReferenceGovernor(path, max_lead_m=1.0)
    behind = Pose(9.5, 0.0, 0.0)  # a robot stuck 0.5 m short of the stop (radius 0.3 m)
    for _ in range(int((path.time_at_s(path.waypoint_s[1]) + 20.0) / DT)):
        gov.advance(DT, behind)
    assert gov.waiting_for_robot
    assert gov.holding_s == 3.0  # nothing of the hold is served before it arrives
    at = Pose(10.0, 0.0, 0.0)
    steps = 0
    while gov.s_m <= path.waypoint_s[1] + 1e-9 and steps < 1000:
        gov.advance(DT, at)
        steps += 1
    assert steps * DT == pytest.approx(3.0, abs=2 * DT)


def test_a_hold_at_the_last_waypoint_delays_done() -> None:
    path = WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN, PLAIN, WaypointOptions(hold_s=4.0)])
    gov = ReferenceGovernor(path, max_lead_m=1.0)
    end = path.end_pose
    for _ in range(int(2 * path.duration_s / DT)):
        gov.advance(DT, gov.desired().pose)
        if gov.tau_s >= path.duration_s:
            break
    assert not gov.done
    assert gov.holding_s == pytest.approx(4.0, abs=0.2)
    for _ in range(int(4.0 / DT) + 5):
        gov.advance(DT, end)
    assert gov.done


def test_an_acceptance_radius_decides_when_a_waypoint_is_reached() -> None:
    wide = [PLAIN, WaypointOptions(accept_radius_m=2.0), PLAIN]
    for options, radius in ((None, LIMITS.arrival_tolerance_m), (wide, 2.0)):
        path = WaypointPath.build(L_SHAPE, LIMITS, options=options)
        gov = ReferenceGovernor(path, max_lead_m=1.0)
        assert path.waypoint_accept_m[1] == radius
        d = gov.desired()
        while gov.reached < 2:
            d = gov.advance(DT, d.pose)
        # Reached when the robot's projection came within the radius along the path.
        assert path.waypoint_s[1] - gov.robot_s_m == pytest.approx(radius, abs=0.05)


def test_a_leg_speed_holds_on_its_leg_and_changes_within_the_acceleration_limit() -> None:
    straight = [[0.0, 0.0], [20.0, 0.0], [40.0, 0.0], [60.0, 0.0]]
    options = [PLAIN, PLAIN, WaypointOptions(speed_mps=0.4), WaypointOptions(speed_mps=0.9)]
    path = WaypointPath.build(straight, LIMITS, options=options)
    assert path.speed_at_s(10.0) == pytest.approx(1.0)
    assert path.speed_at_s(30.0) == pytest.approx(0.4)  # the leg to point 2
    assert path.speed_at_s(50.0) == pytest.approx(0.9)
    # The slower leg is slowed for before it starts; the faster one sped up after.
    assert path.speed_at_s(20.0 - 1e-6) <= 0.4 + 1e-4
    assert path.speed_at_s(40.0 + 1e-6) <= 0.4 + 1e-3
    rows = _rows(path, dt=0.01)
    for a, b in itertools.pairwise(rows):
        assert abs(b[4] - a[4]) / 0.01 <= LIMITS.max_accel_mps2 * 1.001 + 1e-9


def test_the_start_ramp_rises_to_the_first_legs_speed() -> None:
    path = WaypointPath.build([[0.0, 0.0], [30.0, 0.0]], LIMITS,
                              options=[PLAIN, WaypointOptions(speed_mps=0.5)])
    assert path.speed_at_s(15.0) == pytest.approx(0.5)
    assert max(d[4] for d in _rows(path, dt=0.05)) <= 0.5 + 1e-9


def test_the_build_cost_check_counts_the_turns_after_stops() -> None:
    hold = [PLAIN, WaypointOptions(hold_s=1.0), PLAIN]
    for options in (None, hold):
        path = WaypointPath.build(L_SHAPE, LIMITS, options=options)
        assert path_nodes(L_SHAPE, LIMITS, options) >= len(path._s_list)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"hold_s": -1.0}, "hold_s"), ({"hold_s": math.nan}, "hold_s"),
    ({"accept_radius_m": 0.0}, "accept_radius_m"), ({"speed_mps": -0.5}, "speed_mps"),
    ({"speed_mps": math.inf}, "speed_mps"),
])
def test_bad_options_are_refused_naming_the_field(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        WaypointOptions(**kwargs)


def test_options_must_match_the_points_one_for_one() -> None:
    with pytest.raises(ValueError, match="one entry per point"):
        WaypointPath.build(L_SHAPE, LIMITS, options=[PLAIN, PLAIN])


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.booleans(),
                       st.one_of(st.none(), st.floats(0.2, 1.0))), min_size=2, max_size=8),
)
def test_any_path_with_stops_and_leg_speeds_rests_at_each_stop_within_limits(
    spec: list[tuple[float, float, bool, float | None]]
) -> None:
    points = [(x, y) for x, y, _, _ in spec]
    options = [WaypointOptions(hold_s=1.0 if hold else 0.0, speed_mps=speed)
               for _, _, hold, speed in spec]
    refusal = ""
    try:
        path = WaypointPath.build(points, LIMITS, options=options)
    except ValueError as exc:
        refusal = str(exc)
    if refusal:  # reversals at a corner without a stop, all duplicates
        assert "turns by" in refusal or "at least 2 distinct" in refusal
        return
    for i, (x, y, hold, _) in enumerate(spec):
        if hold and i > 0:
            px, py, _, _ = path.geometry_at_s(path.waypoint_s[i])
            assert math.hypot(px - x, py - y) < 2e-3  # (merged points are 1 mm apart)
            assert path.speed_at_s(path.waypoint_s[i]) <= 1e-9
    top = max(s for _, _, _, s in spec[1:] if s is not None) if any(
        s is not None for _, _, _, s in spec[1:]) else 0.0
    rows = _rows(path, dt=0.01)
    for a, b in itertools.pairwise(rows):
        assert abs(b[4] - a[4]) <= LIMITS.max_accel_mps2 * 0.01 * 1.001 + 1e-9
        assert abs(b[5]) <= LIMITS.max_yaw_rate_rad_s * 1.001 + 1e-9
        assert b[4] <= max(LIMITS.cruise_speed_mps, top) + 1e-9
    assert rows[-1][4] == pytest.approx(0.0, abs=1e-9)
