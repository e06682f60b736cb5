"""Following the autopilot's mission: downloads, changes, the current item, refusals.

The peer is a small fake autopilot that answers the mission protocol as ArduPilot
Rover's SITL was measured to (docs/PROTOCOL_NOTES.md): MISSION_COUNT and items on
request, MISSION_CURRENT without a mission id, MISSION_ACK DENIED to a download while
another link uploads. Time is a fake clock.
"""

from __future__ import annotations

from typing import Any

import pytest
from neurotrack.service.mission.follower import POLL_S, RETRY_S, AutopilotMission, Followed
from neurotrack.service.mission.protocol import MissionItem
from neurotrack.service.transports.base import GlobalOrigin
from pymavlink.dialects.v20 import ardupilotmega as mav

ORIGIN = GlobalOrigin(lat_deg=-35.363262, lon_deg=149.165237, alt_m=584.0, stamp_s=0.0)
HOME = MissionItem(0, mav.MAV_FRAME_GLOBAL, 16, -35.363262, 149.165237, 584.0)


def wp(seq: int, dlat: float, dlon: float, **params: float) -> MissionItem:
    return MissionItem(seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, -35.363262 + dlat,
                       149.165237 + dlon, 0.0, **params)


SQUARE = (HOME, wp(1, 0.0001, 0.0), wp(2, 0.0001, 0.0001), wp(3, 0.0, 0.0001))


class FakeAutopilot:
    """Answers the mission protocol from 1/1, as ArduPilot Rover does (see the docstring)."""

    def __init__(self, items: tuple[MissionItem, ...] = SQUARE) -> None:
        self.items = items
        self.seq = 0
        self.uploading = False  # another link is uploading: downloads are DENIED
        self.silent = False
        self.mav = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self.outbox: list[Any] = []
        self.requests = 0

    def _out(self, msg: Any) -> None:
        self.outbox.append(self.mav.decode(bytearray(msg.pack(self.mav))))

    def receive(self, msg: Any) -> None:
        """A message the daemon sent (addressed to 1/1)."""
        if self.silent:
            return
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT"):
            self.requests += 1
            if self.uploading:
                self._out(mav.MAVLink_mission_ack_message(1, 191, mav.MAV_MISSION_DENIED, 0))
            elif kind == "MISSION_REQUEST_LIST":
                self._out(mav.MAVLink_mission_count_message(1, 191, len(self.items), 0))
            else:
                self._out(self.items[msg.seq].to_message(1, 191, local_scale=1e7))

    def current(self) -> None:
        self._out(mav.MAVLink_mission_current_message(self.seq, max(len(self.items) - 1, 0),
                                                      2, 0))


class Rig:
    def __init__(self, autopilot: FakeAutopilot | None = None,
                 origin: GlobalOrigin | None = ORIGIN) -> None:
        self.now = 0.0
        self.origin = origin
        self.autopilot = autopilot or FakeAutopilot()
        self.got: list[Followed] = []
        us = mav.MAVLink(None, srcSystem=1, srcComponent=191)

        def send(msg: Any) -> None:  # packed and parsed, as on a link
            self.autopilot.receive(us.decode(bytearray(msg.pack(us))))

        self.waiting: list[str] = []
        self.follower = AutopilotMission(send=send, clock=lambda: self.now,
                                         origin=lambda: self.origin, on_mission=self.got.append,
                                         on_waiting=self.waiting.append)

    def run(self, seconds: float, step: float = 0.05) -> None:
        """Let time pass, delivering the autopilot's answers (bounded)."""
        end = self.now + seconds
        while self.now < end:
            for msg in self.autopilot.outbox:
                self.follower.handle(msg)
            self.autopilot.outbox.clear()
            self.follower.poll(self.now)
            self.now += step


def test_the_first_download_is_handed_on_as_the_stored_mission_without_home() -> None:
    rig = Rig()
    rig.run(1.0)
    (first,) = rig.got
    assert first.first
    assert first.reason is None
    assert first.mission.waypoint_seqs == (1, 2, 3)  # item 0 is home: never driven
    assert first.mission.start_seq == 1  # the autopilot's current item 0 (home) -> first wp
    assert len(first.mission.items) == 4


def test_an_unchanged_mission_is_not_handed_on_again() -> None:
    rig = Rig()
    rig.run(4 * POLL_S)
    assert len(rig.got) == 1
    assert rig.follower.downloads >= 4


def test_a_waypoint_moved_keeping_the_count_is_noticed_within_five_seconds() -> None:
    rig = Rig()
    rig.run(1.0)
    changed_at = rig.now
    items = list(SQUARE)
    items[2] = wp(2, 0.0002, 0.0001)  # same count: MISSION_CURRENT says nothing new
    rig.autopilot.items = tuple(items)
    while len(rig.got) < 2 and rig.now < changed_at + 10.0:
        rig.autopilot.current()
        rig.run(1.0)
    assert len(rig.got) == 2
    assert rig.now - changed_at <= 5.0
    assert not rig.got[1].first  # a commanded change, not the stored mission


def test_a_new_count_in_mission_current_starts_a_download_at_once() -> None:
    rig = Rig()
    rig.run(0.5)
    rig.autopilot.current()
    rig.run(0.2)
    asked = rig.autopilot.requests
    rig.autopilot.items = (*SQUARE, wp(4, 0.0, 0.0002))
    rig.autopilot.current()  # total 4 now
    rig.run(0.5)  # well before the next poll
    assert rig.autopilot.requests > asked
    assert rig.got[-1].mission.waypoint_seqs == (1, 2, 3, 4)


def test_a_new_current_item_on_the_autopilot_restarts_the_mission_there() -> None:
    rig = Rig()
    rig.autopilot.current()
    rig.run(1.0)
    rig.autopilot.seq = 3  # a ground station's "set current waypoint" on the autopilot
    rig.autopilot.current()
    rig.run(0.2)
    assert rig.got[-1].mission.start_seq == 3
    assert rig.got[-1].mission.start_index == 2
    assert not rig.got[-1].first


def test_a_download_refused_during_an_upload_keeps_the_mission_and_tries_again() -> None:
    rig = Rig()
    rig.run(1.0)
    rig.autopilot.uploading = True
    rig.autopilot.items = SQUARE[:3]
    rig.run(POLL_S + 0.2)
    assert rig.follower.failures >= 1
    assert len(rig.got) == 1  # nothing half-downloaded is handed on
    rig.autopilot.uploading = False
    rig.run(RETRY_S + 0.5)
    assert rig.got[-1].mission.waypoint_seqs == (1, 2)


def test_an_item_the_daemon_cannot_honour_makes_the_whole_mission_undrivable() -> None:
    jump = MissionItem(2, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_JUMP, 0, 0, param1=1, param2=2)
    rig = Rig(FakeAutopilot((HOME, wp(1, 0.0001, 0.0), jump, wp(3, 0.0, 0.0001))))
    rig.run(1.0)
    (got,) = rig.got
    assert got.mission.waypoints_enu == ()
    assert got.reason is not None
    assert "item 2: MAV_CMD_DO_JUMP (177) is not supported" in got.reason


def test_a_global_mission_waits_for_the_origin_then_is_built_around_it() -> None:
    rig = Rig(origin=None)
    rig.run(1.0)
    assert rig.got[-1].mission.waypoints_enu == ()
    assert "origin" in (rig.got[-1].reason or "")
    rig.origin = ORIGIN
    rig.run(0.2)
    mission = rig.got[-1].mission
    assert len(mission.waypoints_enu) == 3
    east, north = mission.waypoints_enu[0]
    assert (east, north) == pytest.approx((0.0, 11.13), abs=0.01)  # 1e-4 deg of latitude


def test_an_empty_autopilot_mission_is_nothing_to_drive_and_says_so() -> None:
    rig = Rig(FakeAutopilot(()))
    rig.run(1.0)
    assert rig.got[-1].mission.is_empty
    assert rig.got[-1].reason == "the autopilot has no mission"


def test_a_silent_autopilot_costs_retries_not_the_follower() -> None:
    autopilot = FakeAutopilot()
    autopilot.silent = True
    rig = Rig(autopilot)
    rig.run(30.0, step=0.1)
    assert rig.got == []
    assert rig.follower.failures >= 1
    autopilot.silent = False
    rig.run(POLL_S + RETRY_S + 1.0)
    assert rig.got[-1].mission.waypoint_seqs == (1, 2, 3)


def test_an_autopilot_that_never_answers_is_the_reason_nothing_is_driven_said_once() -> None:
    autopilot = FakeAutopilot()
    autopilot.silent = True  # as neurotrack sim, which holds no mission
    rig = Rig(autopilot)
    rig.run(30.0, step=0.1)
    assert rig.follower.failures >= 2
    assert rig.waiting == ["the autopilot's mission has not been downloaded yet: timeout: no "
                           "reply from 1/1 after 5 retries (MISSION_REQUEST_LIST)"]
    assert rig.follower.reason == rig.waiting[0]
    autopilot.silent = False
    rig.run(POLL_S + RETRY_S + 1.0)
    assert rig.got[-1].reason is None
    autopilot.silent = True  # a mission is followed: a failed download keeps it, says nothing
    rig.run(30.0, step=0.1)
    assert len(rig.waiting) == 1
    assert rig.got[-1].mission.waypoint_seqs == (1, 2, 3)
