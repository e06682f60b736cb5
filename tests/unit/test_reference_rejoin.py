"""A resumed mission rejoins the leg it was on at the leg's nearest point to the rover.

::

    w0 (3,0) ----------> w1 (3,3)            the leg ending at w1
                  ^
    rover (2,1.5) |-> rejoin point (3, 1.5), then on to w1, w2
"""

from __future__ import annotations

import pytest
from neurotrack.service.control.reference import MissionReference, nearest_on_segment

from neurotrack.geometry import Pose
from neurotrack.waypoints import PathLimits

MISSION = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]


def _first_request(pose: Pose, start: int, rejoin: bool) -> tuple[tuple[float, float], ...]:
    reference = MissionReference(PathLimits(cruise_speed_mps=0.8), 1.0, defer_builds=True)
    reference.set_mission(MISSION, start, keep_driving=False, rejoin=rejoin)
    reference.begin(pose, resume=False)
    request = reference.claim_request()
    assert request is not None
    return request.points


@pytest.mark.parametrize(("point", "nearest"), [
    ((2.0, 1.5), (3.0, 1.5)), ((5.0, -1.0), (3.0, 0.0)), ((3.5, 9.0), (3.0, 3.0))])
def test_the_nearest_point_of_a_segment_is_clamped_to_its_ends(
        point: tuple[float, float], nearest: tuple[float, float]) -> None:
    assert nearest_on_segment(point, (3.0, 0.0), (3.0, 3.0)) == pytest.approx(nearest)


def test_a_resumed_start_goes_through_the_rejoin_point_first() -> None:
    points = _first_request(Pose(2.0, 1.5, 0.0), start=1, rejoin=True)
    assert points == ((2.0, 1.5), (3.0, 1.5), (3.0, 3.0), (0.0, 3.0))


def test_a_rover_already_on_the_leg_drives_straight_on() -> None:
    points = _first_request(Pose(3.1, 1.5, 1.57), start=1, rejoin=True)
    assert points == ((3.1, 1.5), (3.0, 3.0), (0.0, 3.0))


def test_without_rejoin_the_start_heads_for_the_waypoint() -> None:
    assert _first_request(Pose(2.0, 1.5, 0.0), start=1, rejoin=False) == (
        (2.0, 1.5), (3.0, 3.0), (0.0, 3.0))


def test_only_the_first_start_from_rest_rejoins() -> None:
    reference = MissionReference(PathLimits(cruise_speed_mps=0.8), 1.0, defer_builds=True)
    reference.set_mission(MISSION, 1, keep_driving=False, rejoin=True)
    reference.begin(Pose(2.0, 1.5, 0.0), resume=False)
    reference.claim_request()
    reference.begin(Pose(2.0, 1.5, 0.0), resume=False)  # a second start, e.g. after IDLE
    again = reference.claim_request()
    assert again is not None
    assert again.points == ((2.0, 1.5), (3.0, 3.0), (0.0, 3.0))
