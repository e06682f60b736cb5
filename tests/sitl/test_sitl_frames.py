"""SITL: the NED/ENU conversion pinned end to end.

A mission that turns left must make the rover's true ENU heading increase (and a
right turn decrease it), and the rover must end up where the ENU waypoints are.
A sign error anywhere between the daemon's tracker and the simulator's plant
(pose_from_ned, yaw_rate_enu_to_ned, the mission items' NED x/y) fails this.
"""

from __future__ import annotations

import itertools
import math

import pytest

from .conftest import Sitl, closest_approach_m

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize(("turn", "corner", "end", "final_heading"), [
    ("left", (5.0, 0.0), (5.0, 4.0), math.pi / 2),
    ("right", (5.0, 0.0), (5.0, -4.0), -math.pi / 2),
])
def test_a_turn_in_the_mission_turns_the_true_rover_the_same_way(
        sitl: Sitl, turn: str, corner: tuple[float, float], end: tuple[float, float],
        final_heading: float) -> None:
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([corner, end])
    sitl.start_sim(duration_s=22.0)
    truth = sitl.wait_sim()
    assert sitl.stop_daemon()[0] == 0
    assert closest_approach_m(truth, *end) < 0.3, "the rover did not reach the ENU end point"
    last = truth[-1]
    assert abs(math.remainder(last.theta - final_heading, 2 * math.pi)) < 0.15
    sign = 1.0 if turn == "left" else -1.0
    first_turn = next(r for r in truth if abs(r.w_cmd) > 0.2)
    assert sign * first_turn.w_cmd > 0, "the first turn commanded goes the wrong way"
    # The commanded yaw rate integrates to the mission's heading change (ENU, CCW +).
    net_turn = sum(a.w_cmd * (b.t - a.t) for a, b in itertools.pairwise(truth))
    assert abs(net_turn - final_heading) < 0.5, net_turn
    # The true heading first leaves the first leg's heading in the mission's direction.
    first_off = next(r for r in truth if abs(r.theta) > 0.5)
    assert sign * first_off.theta > 0, "the rover turned the wrong way"
    assert first_off.x > 3.0, "the heading changed before the corner"
    # Before the corner the rover drives east along y = 0: x increases, y stays put.
    before = [r for r in truth if r.x < corner[0] - 1.5 and r.v > 0.2]
    assert before
    assert all(abs(r.y) < 0.1 and abs(r.theta) < 0.1 for r in before)
