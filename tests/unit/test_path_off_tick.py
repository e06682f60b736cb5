"""Paths built off the control tick (MissionReference(defer_builds=True), as the daemon runs it).

A waypoint path costs time that grows with the mission; built inside a tick it
once delayed the next tick past the pose timeout (a spurious stop at the start of
a mission in accelerated SITL). These tests count work instead of timing it.
"""

from __future__ import annotations

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.control.reference import START_OFFSET_M
from neurotrack.service.control.scheduler import RateScheduler
from neurotrack.service.control.tick import ControlLoop, TickRecord
from neurotrack.service.daemon import build_control
from neurotrack.service.transports.base import PoseSample, VehicleStatus

from neurotrack.geometry import STOP, Pose
from neurotrack.link.clock import FakeClock
from neurotrack.waypoints import WaypointPath
from tests.counting import python_lines_executed

RATE_HZ = 50.0
DT = 1.0 / RATE_HZ


def _zigzag(n: int) -> list[tuple[float, float]]:
    return [(2.0 + 2.0 * i, 0.8 * (i % 2)) for i in range(n)]


class Rig:
    """A control loop fed poses and heartbeats on a fake clock, like the daemon feeds it."""

    def __init__(self, defer: bool = True) -> None:
        self.control: ControlLoop = build_control(load_config(None, {}), defer_builds=defer)
        self.clock = FakeClock(10.0)
        # The operator selects GUIDED after the daemon is up (the engage rules).
        self.control.on_vehicle(VehicleStatus(False, True, "MANUAL", self.clock.now()))
        self.sched = RateScheduler(RATE_HZ, self.clock.now())
        self.pose = Pose(0.0, 0.0, 0.0)

    def feed(self) -> None:
        now = self.clock.now()
        self.control.on_vehicle(VehicleStatus(True, True, "GUIDED", now))
        self.control.on_pose(PoseSample(self.pose, now))

    def tick(self) -> TickRecord:
        self.feed()
        record = self.control.tick(self.sched.on_wake(self.clock.now()))
        self.clock.advance(DT)
        return record

    def tick_without_pose(self) -> TickRecord:
        now = self.clock.now()
        self.control.on_vehicle(VehicleStatus(True, True, "GUIDED", now))
        record = self.control.tick(self.sched.on_wake(now))
        self.clock.advance(DT)
        return record

    def build_pending(self) -> bool:
        """What the daemon does between ticks: build the claimed request, install it."""
        request = self.control.claim_request()
        if request is None:
            return False
        try:
            result: WaypointPath | ValueError = request.build()
        except ValueError as exc:
            result = exc
        return self.control.install_path(request, result, self.clock.now())


def _first_tracking_tick_lines(n_waypoints: int, defer: bool) -> int:
    rig = Rig(defer)
    rig.control.set_mission(_zigzag(n_waypoints), 0)
    rig.feed()
    lines = python_lines_executed(rig.tick)
    assert rig.control.state.name == "TRACKING"
    return lines


def test_no_tick_builds_a_path_so_its_work_does_not_grow_with_the_mission() -> None:
    _first_tracking_tick_lines(4, defer=True)  # first-call caches warm, as in a long run
    small = _first_tracking_tick_lines(4, defer=True)
    large = _first_tracking_tick_lines(400, defer=True)
    assert large == small
    # The old way, inside the tick, the same first tick does orders of magnitude more.
    inline = _first_tracking_tick_lines(400, defer=False)
    assert inline > 20 * large


def test_a_start_from_rest_sends_zero_until_its_path_is_installed_then_tracks() -> None:
    rig = Rig()
    rig.control.set_mission(_zigzag(5), 0)
    waiting = [rig.tick() for _ in range(5)]  # no one builds the request yet
    assert all(r.state == "tracking" and r.command == STOP for r in waiting)
    assert rig.control.reference.awaiting_path
    assert rig.control.reference.governor is None
    assert rig.build_pending()
    gov = rig.control.reference.governor
    assert gov is not None
    assert not rig.control.reference.awaiting_path
    start = gov.path.sample(0.0)
    assert (start.x, start.y) == (rig.pose.x, rig.pose.y)  # the path starts at the rover
    moving = [rig.tick() for _ in range(25)]
    assert moving[-1].command.v > 0.0
    assert rig.control.reference.path_builds == 1


def test_a_path_for_a_rover_that_has_moved_is_built_again_from_its_newest_pose() -> None:
    rig = Rig()
    rig.control.set_mission(_zigzag(5), 0)
    rig.tick()
    rig.pose = Pose(0.0, 2.0 * START_OFFSET_M, 0.0)  # pushed while the path was being built
    rig.feed()
    assert not rig.build_pending()
    assert rig.control.reference.awaiting_path
    assert rig.control.reference.governor is None
    assert rig.build_pending()
    gov = rig.control.reference.governor
    assert gov is not None
    start = gov.path.sample(0.0)
    assert (start.x, start.y) == (0.0, 2.0 * START_OFFSET_M)
    assert rig.control.reference.path_builds == 2


def test_a_path_for_a_mission_replaced_meanwhile_is_dropped() -> None:
    rig = Rig()
    rig.control.set_mission(_zigzag(5), 0)
    rig.tick()
    stale = rig.control.claim_request()
    assert stale is not None
    rig.control.set_mission([(0.0, 6.0), (4.0, 6.0)], 0)  # while idle-to-tracking: from rest
    assert not rig.control.install_path(stale, stale.build(), rig.clock.now())
    assert rig.control.reference.governor is None
    for _ in range(3):
        rig.tick()
    assert rig.build_pending()
    gov = rig.control.reference.governor
    assert gov is not None
    assert gov.path.end_pose.y == pytest.approx(6.0)


def test_a_takeover_keeps_driving_the_old_path_until_the_new_one_is_ready() -> None:
    rig = Rig()
    rig.control.set_mission(_zigzag(20), 0)
    rig.tick()
    assert rig.build_pending()
    for _ in range(150):  # 3 s: moving along the first path
        record = rig.tick()
        rig.pose = Pose(rig.pose.x + record.command.v * DT, rig.pose.y, 0.0)
    old = rig.control.reference.governor
    assert old is not None
    assert record.command.v > 0.3
    rig.control.set_mission([(rig.pose.x + 5.0, 3.0), (rig.pose.x + 10.0, 3.0)], 0)
    during = rig.tick()
    assert rig.control.reference.awaiting_path
    assert rig.control.reference.governor is old
    assert during.state == "tracking"
    assert during.command.v > 0.3
    assert rig.build_pending()
    new = rig.control.reference.governor
    assert new is not None
    assert new is not old
    # It leaves at the speed commanded when the takeover was requested (at most the
    # cruise speed: a tracker catching up may command more).
    cruise = rig.control.reference.path_limits.cruise_speed_mps
    assert new.path.sample(0.0).v == pytest.approx(min(record.command.v, cruise), abs=1e-9)


def test_an_undrivable_mission_built_off_the_tick_stops_and_says_why() -> None:
    rig = Rig()
    rig.control.set_mission([(5.0, 0.0), (0.0, 0.01)], 0)  # an out-and-back reversal
    rig.tick()
    assert not rig.build_pending()
    assert rig.control.reference.path_errors == 1
    record = rig.tick()
    assert record.state in ("stopping", "holding")
    assert "not drivable" in (rig.control.reason or "")


def test_an_undrivable_path_names_the_item_by_its_mission_seq() -> None:
    rig = Rig()
    # seq 0 home, 1 DO_CHANGE_SPEED, 2 and 4 waypoints: the reversal is at item 2
    rig.control.set_mission([(5.0, 0.0), (0.0, 0.01)], 0, seqs=(2, 4))
    rig.tick()
    assert not rig.build_pending()
    rig.tick()
    assert "at item 2," in (rig.control.reason or "")


def test_a_takeover_built_while_the_rover_drove_on_starts_the_reference_at_the_rover() -> None:
    rig = Rig()
    rig.control.set_mission(_zigzag(20), 0)
    rig.tick()
    assert rig.build_pending()
    for _ in range(150):
        record = rig.tick()
        rig.pose = Pose(rig.pose.x + record.command.v * DT, rig.pose.y, 0.0)
    rig.control.set_mission([(rig.pose.x + 8.0, 0.0), (rig.pose.x + 12.0, 2.0)], 0)
    rig.tick()
    request = rig.control.claim_request()
    assert request is not None
    rig.pose = Pose(rig.pose.x + 0.5, rig.pose.y, 0.0)  # a slow build: 0.5 m further on
    rig.feed()
    assert rig.control.install_path(request, request.build(), rig.clock.now())
    gov = rig.control.reference.governor
    assert gov is not None
    assert gov.robot_s_m == pytest.approx(0.5, abs=0.01)
    assert gov.s_m == pytest.approx(gov.robot_s_m, abs=1e-6)  # not 0.5 m behind the rover
    assert gov.rate == 1.0


def test_a_mission_uploaded_just_before_a_stale_stop_is_the_one_resumed() -> None:
    rig = Rig()
    rig.control.set_mission(_zigzag(20), 0)
    rig.tick()
    assert rig.build_pending()
    for _ in range(100):
        record = rig.tick()
        rig.pose = Pose(rig.pose.x + record.command.v * DT, rig.pose.y, 0.0)
    new_end = (rig.pose.x + 10.0, 3.0)
    rig.control.set_mission([(rig.pose.x + 5.0, 3.0), new_end], 0)
    assert rig.tick().state == "tracking"  # the takeover's path is requested, not built yet
    for _ in range(100):  # the poses stop before it is built: stop, hold
        record = rig.tick_without_pose()
    assert record.state == "holding"
    assert not rig.control.reference.awaiting_path  # the request went with the stop
    resumed = rig.tick()
    assert resumed.state == "tracking"
    # The resume drives the new mission (from rest, a new path), not the old path.
    assert rig.control.reference.awaiting_path
    assert rig.build_pending()
    gov = rig.control.reference.governor
    assert gov is not None
    assert (gov.path.end_pose.x, gov.path.end_pose.y) == pytest.approx(new_end)
    assert gov.path.sample(0.0).v == 0.0
