"""The mission server against hostile senders, message by message on a fake clock:
bad values get the protocol's refusal (never an exception), and a second sender
with the same ids cannot mix items into an upload (issue 10, findings 5 and 7)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.unit.test_mission_server import US, Client, FakeLink, Rig, acks


class UdpLink(FakeLink):
    """A udpin link seen from the server: ``source`` is the datagram's sender, and
    ``send_to`` replies to one sender (as MavlinkLink does)."""

    def __init__(self) -> None:
        super().__init__()
        self.source: Any = None
        self.to: list[Any] = []

    def send_to(self, msg: Any, source: Any) -> None:
        self.send(msg)
        self.to.append(source)


def command(seq: float, kind: str = "long") -> Any:
    if kind == "long":
        return Client()(mav.MAVLink_command_long_message(*US, 224, 0, seq, 0, 0, 0, 0, 0, 0))
    return Client()(mav.MAVLink_command_int_message(*US, 0, 224, 0, 0, seq, 0, 0, 0, 0, 0, 0))


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_legacy_item_with_a_non_finite_x_is_refused_with_an_ack(
        tmp_path: Path, value: float) -> None:
    # Finding 5: ValueError in choose_reply_scale, no ACK, the client waited it out.
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item(0, 1.0, 2.0))
    rig.feed(rig.gcs.item(1, value, 2.0))
    assert acks(rig.link) == [mav.MAV_MISSION_INVALID_PARAM5_X]
    assert rig.store.load() is None
    assert not rig.server.upload_in_progress


@pytest.mark.parametrize("seq", [math.inf, -math.inf, math.nan, 1e23, -1.0, 2.5, 2.0**31])
@pytest.mark.parametrize("kind", ["long", "int"])
def test_set_current_by_command_with_a_bad_item_number_is_denied(
        tmp_path: Path, seq: float, kind: str) -> None:
    # Finding 5: OverflowError at round(inf), no COMMAND_ACK.
    rig = Rig(tmp_path)
    rig.upload_local([(0.0, 0.0), (10.0, 0.0)])
    rig.link.take()
    rig.feed(command(seq, kind))
    replies = [m for m in rig.link.sent if m.get_type() == "COMMAND_ACK"]
    assert [(m.command, m.result) for m in replies] == [(224, mav.MAV_RESULT_DENIED)]


def test_set_current_by_command_to_an_existing_item_is_accepted(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(0.0, 0.0), (10.0, 0.0)])
    rig.link.take()
    rig.feed(command(1.0))
    assert [m.result for m in rig.link.sent if m.get_type() == "COMMAND_ACK"] == [
        mav.MAV_RESULT_ACCEPTED]


def test_two_stations_with_the_same_ids_cannot_mix_their_items(tmp_path: Path) -> None:
    # Finding 7: 255/190 (QGC and MAVProxy) interleaving items got a mixed mission.
    link = UdpLink()
    store = MissionStore(tmp_path / "mission.json")
    server = MissionServer(store=store, origin=lambda: None, on_mission=lambda _m: None,
                           clock=lambda: 0.0)
    first, second = Client(), Client()
    a, b = ("127.0.0.1", 5000), ("127.0.0.1", 6000)

    def feed(msg: Any, source: Any) -> None:
        link.source = source
        server.handle(msg, link)

    feed(first.count(3), a)
    feed(second.count(3), b)
    assert acks(link) == [mav.MAV_MISSION_DENIED]
    assert link.to[-1] == b  # the refusal went to the second station only
    for seq in range(3):
        feed(second.item(seq, 99.0, 99.0), b)  # ignored: not the uploader's address
        feed(first.item(seq, float(seq), 0.0), a)
    assert acks(link) == [mav.MAV_MISSION_DENIED, mav.MAV_MISSION_ACCEPTED]
    assert link.to[-1] == a
    stored = store.load()
    assert stored is not None
    assert [it.x for it in stored.items] == [0.0, 1.0, 2.0]


class CountingStore(MissionStore):
    """The real store, counting its writes (each is two fsyncs)."""

    saves = 0

    def save(self, mission: Any) -> None:
        self.saves += 1
        super().save(mission)


def flood_rig(tmp_path: Path) -> Rig:
    rig = Rig(tmp_path)
    rig.store = CountingStore(tmp_path / "counted.json")
    rig.server = MissionServer(store=rig.store, origin=lambda: None,
                               on_mission=rig.missions.append, clock=lambda: rig.now)
    rig.upload_local([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)])
    rig.link.take()
    return rig


def test_a_set_current_flood_stores_and_rebuilds_at_most_four_times_a_second(
        tmp_path: Path) -> None:
    # Finding 4: at 50/s each SET_CURRENT did two fsyncs and a path rebuild.
    rig = flood_rig(tmp_path)
    store = rig.store
    assert isinstance(store, CountingStore)
    saves0, missions0 = store.saves, len(rig.missions)
    for k in range(100):  # 50/s for 2 s, alternating items 1 and 2
        rig.feed(rig.gcs(mav.MAVLink_mission_set_current_message(*US, 1 + k % 2)))
        rig.tick(0.02)
    rig.tick(0.3)
    currents = [m.seq for m in rig.link.sent if m.get_type() == "MISSION_CURRENT"]
    assert currents == [1 + k % 2 for k in range(100)]  # every one answered at once
    assert store.saves - saves0 <= 2.0 / 0.25 + 2
    assert len(rig.missions) - missions0 <= 2.0 / 0.25 + 2
    assert rig.server.current is not None
    assert rig.server.current.start_seq == 2  # the last one wins
    assert store.load() == rig.server.current


def test_a_clear_flood_writes_the_store_once(tmp_path: Path) -> None:
    rig = flood_rig(tmp_path)
    store = rig.store
    assert isinstance(store, CountingStore)
    saves0 = store.saves
    for _ in range(100):
        rig.feed(rig.gcs(mav.MAVLink_mission_clear_all_message(*US, 0)))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED] * 100
    assert store.saves - saves0 == 1
    assert rig.server.current is not None
    assert rig.server.current.is_empty


def _speed_item(client: Client, seq: int, frame: int, x: float) -> Any:
    return client(mav.MAVLink_mission_item_message(
        *US, seq, frame, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 2.0, -1, 0, x, 0.0, 0, 0))


@pytest.mark.parametrize(("frame", "x"), [(5, 532178.0), (0, 500.0), (2, math.nan)])
def test_a_do_item_whose_unused_x_cannot_go_back_as_an_int_is_refused(
        tmp_path: Path, frame: int, x: float) -> None:
    # Found by the fuzz suite: stored, then every download of it raised struct.error
    # (or ValueError for NaN) in the server, and the client timed out.
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item(0, 1.0, 2.0))
    rig.feed(_speed_item(rig.gcs, 1, frame, x))
    assert acks(rig.link) == [mav.MAV_MISSION_INVALID_PARAM5_X]
    assert rig.store.load() is None


def test_a_local_do_item_with_a_nan_x_is_stored_and_downloaded_as_floats(
        tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item(0, 1.0, 2.0))
    rig.feed(_speed_item(rig.gcs, 1, mav.MAV_FRAME_LOCAL_NED, math.nan))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    rig.link.take()
    rig.feed(rig.gcs(mav.MAVLink_mission_request_list_message(*US, 0)))
    for seq in range(2):
        rig.feed(rig.gcs(mav.MAVLink_mission_request_int_message(*US, seq, 0)))
    assert [m.get_type() for m in rig.link.sent] == ["MISSION_COUNT", "MISSION_ITEM",
                                                     "MISSION_ITEM"]
