"""Mission progress for a ground station: MISSION_CURRENT and MISSION_ITEM_REACHED.

Driven tick by tick on a fake clock; what goes out is decoded as a ground station
would decode it.
"""

from __future__ import annotations

from typing import Any

from neurotrack.service.mavlink.progress import (
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    MISSION_STATE_PAUSED,
    NO_MISSION_TOTAL,
    MissionProgress,
    MissionView,
)
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#  seq: 0 home, 1 wp, 2 DO_CHANGE_SPEED, 3 wp (hold 5 s), 4 wp
SQUARE = MissionView(items=5, waypoint_seqs=(1, 3, 4), start_index=0, hold_s=(0.0, 5.0, 0.0))


class RecordingLink:
    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(self, 1, 191)
        self.messages: list[Any] = []

    def send(self, msg: Any) -> None:
        self.messages.append(mavlink2.MAVLink(None).parse_buffer(msg.pack(self.mav))[0])

    def of(self, kind: str) -> list[Any]:
        return [m for m in self.messages if m.get_type() == kind]


def _rig(view: MissionView = SQUARE) -> tuple[MissionProgress, RecordingLink, list[str]]:
    link, texts = RecordingLink(), []
    progress = MissionProgress([link], lambda text, severity: texts.append(text))
    progress.set_mission(view)
    return progress, link, texts


def _tick(progress: MissionProgress, now: float, **kw: Any) -> Any:
    args: dict[str, Any] = {"tracking": True, "waypoint_index": 0, "reached_index": None,
                            "complete": False, "guided": True}
    args.update(kw)
    return progress.update(now, **args)


def test_mission_current_goes_out_once_a_second_while_nothing_changes() -> None:
    progress, link, _ = _rig()
    for k in range(250):  # 5 s of a 50 Hz loop
        _tick(progress, k * 0.02)
    assert len(link.of("MISSION_CURRENT")) == 5
    msg = link.of("MISSION_CURRENT")[0]
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
    assert (msg.seq, msg.total, msg.mission_state, msg.mission_mode) == (
        1, 4, MISSION_STATE_ACTIVE, 1)  # total: the last item's seq, as the spec says


def test_mission_current_goes_out_at_once_when_the_item_changes() -> None:
    progress, link, _ = _rig()
    _tick(progress, 0.0)
    _tick(progress, 0.02, waypoint_index=1, reached_index=0)
    assert [m.seq for m in link.of("MISSION_CURRENT")] == [1, 3]


def test_each_waypoint_is_reported_reached_once_in_order_by_its_seq() -> None:
    progress, link, texts = _rig()
    _tick(progress, 0.0)
    _tick(progress, 1.0, waypoint_index=1, reached_index=0)
    _tick(progress, 1.02, waypoint_index=1, reached_index=0)  # still reached: not again
    _tick(progress, 2.0, waypoint_index=2, reached_index=2)  # two at once: both, in order
    assert [m.seq for m in link.of("MISSION_ITEM_REACHED")] == [1, 3, 4]
    assert texts == ["neurotrack: reached item 1", "neurotrack: reached item 3, holding 5 s",
                     "neurotrack: reached item 4"]


def test_states_follow_the_mission_from_loaded_to_complete() -> None:
    progress, _, _ = _rig()
    assert _tick(progress, 0.0, tracking=False, waypoint_index=None).mission_state == (
        MISSION_STATE_NOT_STARTED)
    assert _tick(progress, 0.1).mission_state == MISSION_STATE_ACTIVE
    paused = _tick(progress, 0.2, tracking=False, waypoint_index=None, guided=False)
    assert (paused.mission_state, paused.mission_mode) == (MISSION_STATE_PAUSED, 2)
    done = _tick(progress, 0.3, tracking=False, waypoint_index=2, reached_index=2,
                 complete=True)
    assert (done.seq, done.mission_state) == (4, MISSION_STATE_COMPLETE)


def test_without_a_mission_total_is_uint16_max_and_nothing_is_reached() -> None:
    progress, link, _ = _rig(MissionView())
    current = _tick(progress, 0.0, tracking=False, waypoint_index=None, reached_index=None,
                    guided=None)
    assert (current.seq, current.total, current.mission_state, current.mission_mode) == (
        0, NO_MISSION_TOTAL, MISSION_STATE_NO_MISSION, 0)
    assert link.of("MISSION_ITEM_REACHED") == []


def test_a_mission_started_at_a_later_item_reports_none_before_it_reached() -> None:
    later = MissionView(items=5, waypoint_seqs=(1, 3, 4), start_index=1, hold_s=(0, 0, 0))
    progress, link, _ = _rig(later)
    # A path from the rover through items 3, 4: "reached" the one before it (index 0)
    _tick(progress, 0.0, waypoint_index=1, reached_index=0)
    assert link.of("MISSION_ITEM_REACHED") == []
    idle = _tick(progress, 0.1, tracking=False, waypoint_index=None, reached_index=None)
    assert idle.seq == 3  # not driving: the next item still to reach


def test_a_new_mission_starts_the_count_again() -> None:
    progress, link, _ = _rig()
    _tick(progress, 0.0, waypoint_index=2, reached_index=1)
    progress.set_mission(SQUARE)
    _tick(progress, 0.1, waypoint_index=1, reached_index=0)
    assert [m.seq for m in link.of("MISSION_ITEM_REACHED")] == [1, 3, 1]
