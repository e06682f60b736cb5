"""The daemon's mission server, driven message by message on a fake clock."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.service.mission.model import Mission
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from neurotrack.service.transports.base import GlobalOrigin
from pymavlink.dialects.v20 import ardupilotmega as mav

ORIGIN = GlobalOrigin(lat_deg=47.3977419, lon_deg=8.5455938, alt_m=488.0, stamp_s=0.0)
US = (1, 191)


class FakeLink:
    """Records what the server sends (our ReplyLink interface), packed and parsed back
    as a real link would, so every reply is known to be a valid MAVLink 2 frame."""

    def __init__(self) -> None:
        self.sent: list[Any] = []
        self._mav = mav.MAVLink(None, srcSystem=1, srcComponent=191)

    def send(self, msg: Any) -> None:
        self.sent.append(self._mav.decode(bytearray(msg.pack(self._mav))))

    def types(self) -> list[str]:
        return [m.get_type() for m in self.sent]

    def take(self) -> list[Any]:
        out, self.sent = self.sent, []
        return out


class Client:
    """Builds messages as a GCS would send them (packed and parsed, so ids are real)."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def __call__(self, msg: Any) -> Any:
        return self.mav.decode(bytearray(msg.pack(self.mav)))

    def count(self, n: int, mission_type: int = 0, target: tuple[int, int] = US) -> Any:
        return self(mav.MAVLink_mission_count_message(*target, n, mission_type))

    def item_int(self, seq: int, x: int, y: int, *, frame: int = 1, command: int = 16) -> Any:
        return self(mav.MAVLink_mission_item_int_message(
            *US, seq, frame, command, 0, 1, 0, 0, 0, 0, x, y, 0, 0))

    def item(self, seq: int, x: float, y: float, *, frame: int = 1) -> Any:
        return self(mav.MAVLink_mission_item_message(
            *US, seq, frame, 16, 0, 1, 0, 0, 0, 0, x, y, 0, 0))


class Rig:
    def __init__(self, tmp_path: Path, origin: GlobalOrigin | None = None) -> None:
        self.now = 0.0
        self.origin = origin
        self.missions: list[Mission] = []
        self.store = MissionStore(tmp_path / "mission.json")
        self.link = FakeLink()
        self.gcs = Client()
        self.server = MissionServer(
            store=self.store, origin=lambda: self.origin, on_mission=self.missions.append,
            clock=lambda: self.now,
        )

    def feed(self, msg: Any) -> None:
        self.server.handle(msg, self.link)

    def tick(self, dt_s: float) -> None:
        self.now += dt_s
        self.server.poll(self.now)

    def upload_local(self, points_ned_m: list[tuple[float, float]]) -> None:
        self.feed(self.gcs.count(len(points_ned_m)))
        for seq, (x, y) in enumerate(points_ned_m):
            self.feed(self.gcs.item_int(seq, round(x * 1e4), round(y * 1e4)))


def requested(link: FakeLink) -> list[int]:
    return [m.seq for m in link.sent if m.get_type() in {"MISSION_REQUEST_INT", "MISSION_REQUEST"}]


def acks(link: FakeLink) -> list[int]:
    return [m.type for m in link.sent if m.get_type() == "MISSION_ACK"]


def texts(link: FakeLink) -> str:
    return "".join(m.text for m in link.sent if m.get_type() == "STATUSTEXT")


def test_local_upload_is_acked_persisted_and_converted_to_enu(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(0.0, 0.0), (10.0, 2.5)])  # NED: 10 m north, 2.5 m east
    assert requested(rig.link) == [0, 1]
    assert all(m.target_system == 255 and m.target_component == 190 for m in rig.link.sent)
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert rig.missions[-1].waypoints_enu == ((0.0, 0.0), (2.5, 10.0))
    assert rig.store.load() == rig.missions[-1] == rig.server.current


def test_out_of_order_item_is_ignored_and_the_expected_one_re_requested(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(3))
    rig.feed(rig.gcs.item_int(1, 0, 0))  # skipped ahead
    assert requested(rig.link) == [0, 0]
    rig.feed(rig.gcs.item_int(0, 0, 0))
    rig.feed(rig.gcs.item_int(2, 0, 0))  # skipped ahead again
    assert requested(rig.link) == [0, 0, 1, 1]
    assert acks(rig.link) == []


def test_duplicate_item_is_ignored_and_the_expected_one_re_requested(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 10_000, 0))
    rig.feed(rig.gcs.item_int(0, 99_999, 0))  # immediate echo of our own request: no storm
    assert requested(rig.link) == [0, 1]
    rig.now += 0.1
    rig.feed(rig.gcs.item_int(0, 99_999, 0))  # a late duplicate: re-request item 1
    assert requested(rig.link) == [0, 1, 1]
    rig.feed(rig.gcs.item_int(1, 20_000, 0))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert rig.missions[-1].items[0].x == 1.0  # the duplicate did not overwrite item 0


def test_silent_uploader_is_re_requested_then_cancelled_and_old_mission_stays(
    tmp_path: Path,
) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(1.0, 1.0)])
    old = rig.server.current
    rig.link.take()
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 0, 0))
    for _ in range(40):  # 4 s of silence at 10 Hz
        rig.tick(0.1)
    assert requested(rig.link) == [0, 1, 1, 1, 1, 1, 1]  # first request + 5 retries
    assert acks(rig.link) == [mav.MAV_MISSION_OPERATION_CANCELLED]
    assert "timed out" in texts(rig.link)
    assert rig.server.current == old == rig.store.load()
    assert not rig.server.upload_in_progress


def test_retry_interval_is_the_item_timeout(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(1))
    rig.tick(0.24)
    assert requested(rig.link) == [0]
    rig.tick(0.02)
    assert requested(rig.link) == [0, 0]


def test_unsupported_command_is_refused_and_the_old_mission_stays(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(1.0, 1.0)])
    old, on_disk = rig.server.current, rig.store.path.read_bytes()
    rig.link.take()
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 0, 0))
    rig.feed(rig.gcs.item_int(1, 0, 0, command=mav.MAV_CMD_NAV_LOITER_UNLIM))
    assert acks(rig.link) == [mav.MAV_MISSION_UNSUPPORTED]
    assert "MAV_CMD_NAV_LOITER_UNLIM (17) is not supported" in texts(rig.link)
    assert rig.server.current == old
    assert rig.store.path.read_bytes() == on_disk
    assert len(rig.missions) == 1
    rig.feed(rig.gcs.item_int(2, 0, 0))  # the transfer is over: nothing more is asked
    assert requested(rig.link) == [0, 1]


def test_unsupported_frame_is_refused(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(1))
    rig.feed(rig.gcs.item_int(0, 0, 0, frame=mav.MAV_FRAME_BODY_FRD))
    assert acks(rig.link) == [mav.MAV_MISSION_UNSUPPORTED_FRAME]


def test_global_item_before_the_origin_is_known_is_refused_with_a_reason(tmp_path: Path) -> None:
    rig = Rig(tmp_path, origin=None)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))  # home
    rig.feed(rig.gcs.item_int(1, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
    assert acks(rig.link) == [mav.MAV_MISSION_DENIED]
    assert "GPS_GLOBAL_ORIGIN" in texts(rig.link)
    assert rig.server.current is None
    assert not rig.store.path.exists()


def test_global_items_are_converted_around_the_origin(tmp_path: Path) -> None:
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))  # home
    rig.feed(rig.gcs.item_int(1, 473978319, 85455938, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT))
    mission = rig.missions[-1]
    assert mission.waypoint_seqs == (1,)  # home is stored, not driven
    (x, y), = mission.waypoints_enu
    assert x == pytest.approx(0.0, abs=1e-6)
    # 9e-5 deg of latitude, on ArduPilot's sphere (a WGS-84 plane said 10.007 m here)
    assert y == pytest.approx(900 * 0.011131884502145034, abs=1e-9)
    assert mission.origin_lat_deg == ORIGIN.lat_deg
    assert mission.start_seq == 1


def test_home_item_needs_no_origin(tmp_path: Path) -> None:
    rig = Rig(tmp_path, origin=None)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))
    rig.feed(rig.gcs.item_int(1, 100_000, 0))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert rig.missions[-1].waypoints_enu == ((0.0, 10.0),)


def test_legacy_mission_item_is_accepted_and_requests_follow_in_kind(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item(0, 1.5, -2.0))
    rig.feed(rig.gcs.item(1, 3.0, 4.0))
    assert rig.link.types() == ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert rig.missions[-1].waypoints_enu == ((-2.0, 1.5), (4.0, 3.0))


def test_legacy_mission_request_is_answered_with_mission_item(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(1.25, -3.5)])
    rig.link.take()
    rig.feed(rig.gcs(mav.MAVLink_mission_request_list_message(*US, 0)))
    rig.feed(rig.gcs(mav.MAVLink_mission_request_message(*US, 0, 0)))
    count, item = rig.link.take()
    assert count.get_type() == "MISSION_COUNT"
    assert count.count == 1
    assert item.get_type() == "MISSION_ITEM"
    assert (item.x, item.y) == (1.25, -3.5)


def test_download_returns_the_uploaded_integers(tmp_path: Path) -> None:
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))
    rig.feed(rig.gcs.item_int(1, 473977401, 85455999, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT))
    rig.link.take()
    rig.feed(rig.gcs(mav.MAVLink_mission_request_list_message(*US, 0)))
    for seq in (0, 1):
        rig.feed(rig.gcs(mav.MAVLink_mission_request_int_message(*US, seq, 0)))
    _, home, wp = rig.link.take()
    assert (home.x, home.y, home.frame) == (473977419, 85455938, 0)
    assert (wp.x, wp.y, wp.frame) == (473977401, 85455999, 3)


@pytest.mark.parametrize(
    ("scale", "north_m"), [(1e4, 150.0), (1e7, 150.0), (1e7, 1.0), (1e4, 0.05)]
)
def test_local_integer_scaling_of_real_tools_and_of_the_spec_is_recognised(
    tmp_path: Path, scale: float, north_m: float
) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(1))
    rig.feed(rig.gcs.item_int(0, round(north_m * scale), 0))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert rig.missions[-1].waypoints_enu == ((0.0, pytest.approx(north_m)),)
    rig.link.take()
    rig.feed(rig.gcs(mav.MAVLink_mission_request_int_message(*US, 0, 0)))
    reply_scale = 1e7 if north_m >= 1.0 else 1e4  # the tools' scaling where unambiguous
    assert rig.link.sent[0].x == round(north_m * reply_scale)


def test_ambiguous_local_scaling_is_refused(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(1))
    rig.feed(rig.gcs.item_int(0, 5_000_000, 0))  # 500 m (spec) or 0.5 m (MAVProxy)?
    assert acks(rig.link) == [mav.MAV_MISSION_INVALID_PARAM5_X]
    assert "ambiguous" in texts(rig.link)
    assert rig.server.current is None


def test_second_uploader_is_denied_while_an_upload_runs(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    other = Client(sysid=254, compid=190)
    rig.feed(rig.gcs.count(2))
    rig.feed(other.count(1))
    rig.feed(other(mav.MAVLink_mission_clear_all_message(*US, 0)))
    denied = [m for m in rig.link.sent if m.get_type() == "MISSION_ACK"]
    assert [(m.type, m.target_system) for m in denied] == [(mav.MAV_MISSION_DENIED, 254)] * 2
    rig.feed(rig.gcs.item_int(0, 0, 0))
    rig.feed(rig.gcs.item_int(1, 0, 0))
    assert acks(rig.link)[-1] == mav.MAV_MISSION_ACCEPTED


def test_fence_and_rally_are_rejected_cleanly(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(3, mission_type=mav.MAV_MISSION_TYPE_FENCE))
    rig.feed(rig.gcs(mav.MAVLink_mission_request_list_message(*US, mav.MAV_MISSION_TYPE_RALLY)))
    assert acks(rig.link) == [mav.MAV_MISSION_UNSUPPORTED] * 2
    assert [m.mission_type for m in rig.link.sent] == [1, 2]
    assert not rig.server.upload_in_progress


def test_too_many_items_are_refused_with_no_space(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(2001))
    assert acks(rig.link) == [mav.MAV_MISSION_NO_SPACE]
    assert rig.link.types() == ["STATUSTEXT", "MISSION_ACK"]  # the reason before the end
    assert not rig.server.upload_in_progress


def test_waypoint_too_far_from_the_origin_is_refused(tmp_path: Path) -> None:
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))
    rig.feed(rig.gcs.item_int(1, 483977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))  # +1 deg
    assert acks(rig.link) == [mav.MAV_MISSION_INVALID_PARAM5_X]
    assert "from the origin" in texts(rig.link)


def test_messages_for_another_component_are_ignored(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(rig.gcs.count(1, target=(1, 1)))  # the autopilot's
    rig.feed(rig.gcs.count(1, target=(1, 0)))  # broadcast: the autopilot answers that
    assert rig.link.sent == []


def test_lost_final_ack_is_repeated_when_the_last_item_is_resent(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(0.0, 0.0), (1.0, 0.0)])
    rig.link.take()
    rig.tick(1.5)
    rig.feed(rig.gcs.item_int(1, 10_000, 0))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert len(rig.missions) == 1


def test_count_zero_and_clear_all_clear_the_mission(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(1.0, 1.0)])
    rig.feed(rig.gcs.count(0))
    assert rig.missions[-1].is_empty
    assert rig.store.load() == rig.missions[-1]
    rig.upload_local([(1.0, 1.0)])
    rig.feed(rig.gcs(mav.MAVLink_mission_clear_all_message(*US, mav.MAV_MISSION_TYPE_ALL)))
    assert rig.missions[-1].is_empty
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED] * 4


def test_set_current_moves_the_start_and_answers_mission_current(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)])
    rig.link.take()
    rig.feed(rig.gcs(mav.MAVLink_mission_set_current_message(*US, 2)))
    (current,) = rig.link.take()
    assert (current.get_type(), current.seq, current.total) == ("MISSION_CURRENT", 2, 3)
    assert rig.missions[-1].start_seq == 2
    assert rig.missions[-1].active_waypoints_enu == ((0.0, 2.0),)
    assert json.loads(rig.store.path.read_text())["start_seq"] == 2
    rig.feed(rig.gcs(mav.MAVLink_mission_set_current_message(*US, 7)))  # no such item
    assert "does not exist" in texts(rig.link)
    assert [m.get_type() for m in rig.link.sent if m.get_type() != "STATUSTEXT"] == [
        "MISSION_CURRENT"
    ]
    assert rig.link.sent[-1].seq == 2
    assert len(rig.missions) == 2


def test_do_set_mission_current_command_is_acked(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(0.0, 0.0), (1.0, 0.0)])
    rig.link.take()
    for seq, result in ((1, mav.MAV_RESULT_ACCEPTED), (5, mav.MAV_RESULT_DENIED)):
        rig.feed(rig.gcs(mav.MAVLink_command_long_message(
            *US, mav.MAV_CMD_DO_SET_MISSION_CURRENT, 0, seq, 0, 0, 0, 0, 0, 0)))
        ack = next(m for m in rig.link.take() if m.get_type() == "COMMAND_ACK")
        assert ack.result == result
    assert rig.server.current is not None
    assert rig.server.current.start_seq == 1


def test_download_that_straddles_an_upload_returns_one_whole_mission(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    reader = Client(sysid=250, compid=190)
    rig.upload_local([(1.0, 0.0), (2.0, 0.0)])
    rig.feed(reader(mav.MAVLink_mission_request_list_message(*US, 0)))
    rig.feed(reader(mav.MAVLink_mission_request_int_message(*US, 0, 0)))
    rig.upload_local([(9.0, 0.0), (8.0, 0.0)])
    rig.link.take()
    rig.feed(reader(mav.MAVLink_mission_request_int_message(*US, 1, 0)))
    assert rig.link.sent[0].x == 20_000_000  # 2 m from the old snapshot, not 8 m


def test_store_failure_refuses_the_upload_and_keeps_the_old_mission(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(1.0, 1.0)])
    old = rig.server.current
    rig.store.path.unlink()
    rig.store.path.mkdir()  # the rename onto a directory fails
    rig.link.take()
    rig.upload_local([(2.0, 2.0)])
    assert acks(rig.link) == [mav.MAV_MISSION_ERROR]
    assert "cannot save" in texts(rig.link)
    assert rig.server.current == old


def test_the_stored_mission_is_active_after_a_restart(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.upload_local([(3.0, 4.0)])
    again = Rig(tmp_path)
    assert again.server.current == rig.server.current
    assert again.missions == []  # on_mission is only for changes


# --- whatever arrives, memory and disk agree and only a completed transfer switches -----

_events = st.lists(
    st.one_of(
        st.tuples(st.just("count"), st.integers(0, 4), st.sampled_from([255, 254])),
        st.tuples(st.just("item"), st.integers(0, 4), st.sampled_from([255, 254])),
        st.tuples(st.just("bad_item"), st.integers(0, 4), st.just(255)),
        st.tuples(st.just("clear"), st.just(0), st.sampled_from([255, 254])),
        st.tuples(st.just("ack"), st.just(15), st.just(255)),
        st.tuples(st.just("tick"), st.integers(1, 30), st.just(0)),
    ),
    max_size=40,
)


@settings(max_examples=150, deadline=None)
@given(events=_events)
def test_any_message_sequence_keeps_memory_and_disk_in_step(tmp_path_factory: Any,
                                                            events: list[Any]) -> None:
    rig = Rig(tmp_path_factory.mktemp("prop"))
    clients = {255: rig.gcs, 254: Client(sysid=254)}
    for kind, value, sysid in events:
        gcs = clients.get(sysid, rig.gcs)
        before = len(rig.missions)
        rig.link.take()
        if kind == "count":
            rig.feed(gcs.count(value))
        elif kind == "item":
            rig.feed(gcs.item_int(value, 10_000 * value, 0))
        elif kind == "bad_item":
            rig.feed(gcs.item_int(value, 0, 0, command=mav.MAV_CMD_NAV_LAND))
        elif kind == "clear":
            rig.feed(gcs(mav.MAVLink_mission_clear_all_message(*US, 0)))
        elif kind == "ack":
            rig.feed(gcs(mav.MAVLink_mission_ack_message(*US, value, 0)))
        else:
            rig.tick(value / 10)
        switched = len(rig.missions) - before
        assert switched in (0, 1)
        if switched:  # a switch is always acknowledged as accepted, in the same step
            assert mav.MAV_MISSION_ACCEPTED in acks(rig.link)
        elif mav.MAV_MISSION_ACCEPTED in acks(rig.link):  # else only a repeated final ACK
            # (for any re-sent last seq: the server repeats the ACK without re-reading it),
            # or a clear (or COUNT 0) of what is empty already (no write)
            current = rig.server.current
            assert kind in ("item", "bad_item") or (
                kind in ("clear", "count") and (current is None or current.is_empty))
        assert rig.store.load() == rig.server.current
    for mission in rig.missions:
        assert [it.seq for it in mission.items] == list(range(len(mission.items)))


def test_global_mission_follows_a_moved_origin_to_the_same_places_on_earth(
    tmp_path: Path,
) -> None:
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))
    rig.feed(rig.gcs.item_int(1, 473978319, 85455938, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT))
    (_, y_before), = rig.missions[-1].waypoints_enu
    rig.tick(0.1)
    assert len(rig.missions) == 1  # same origin: nothing to do
    rig.origin = GlobalOrigin(ORIGIN.lat_deg + 4.5e-5, ORIGIN.lon_deg, 488.0, 5.0)  # ~5 m north
    rig.tick(0.1)
    assert len(rig.missions) == 2
    (x_after, y_after), = rig.missions[-1].waypoints_enu
    assert x_after == pytest.approx(0.0, abs=1e-6)
    assert y_after == pytest.approx(y_before - 5.0035, abs=0.01)
    assert rig.store.load() == rig.server.current == rig.missions[-1]
    assert rig.missions[-1].origin_lat_deg == rig.origin.lat_deg
    rig.tick(0.1)
    assert len(rig.missions) == 2  # once


def test_local_mission_stays_at_the_same_places_on_earth_when_the_origin_moves(
    tmp_path: Path,
) -> None:
    """An autopilot that reboots mid-mission sets its new origin where the rover
    stands: local metres from the old origin would all move by the distance driven."""
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.upload_local([(1.0, 2.0)])  # NED: 1 m north, 2 m east
    assert rig.missions[-1].waypoints_enu == ((2.0, 1.0),)
    assert rig.missions[-1].origin_lat_deg == ORIGIN.lat_deg
    rig.origin = GlobalOrigin(ORIGIN.lat_deg + 4.5e-5, ORIGIN.lon_deg, 488.0, 5.0)  # ~5 m north
    rig.tick(0.1)
    assert len(rig.missions) == 2
    (x_after, y_after), = rig.missions[-1].waypoints_enu
    assert x_after == pytest.approx(2.0, abs=1e-6)
    assert y_after == pytest.approx(1.0 - 5.0035, abs=0.01)
    assert rig.store.load() == rig.server.current == rig.missions[-1]
    assert rig.missions[-1].items == rig.missions[0].items  # downloads still say 1 m / 2 m
    rig.origin = ORIGIN  # and back: where it started
    rig.tick(0.1)
    assert rig.missions[-1].waypoints_enu[0] == pytest.approx((2.0, 1.0), abs=1e-6)


def test_local_mission_accepted_before_the_origin_records_the_first_origin_heard(
    tmp_path: Path,
) -> None:
    rig = Rig(tmp_path, origin=None)
    rig.upload_local([(1.0, 2.0)])
    assert rig.missions[-1].origin_lat_deg is None
    rig.origin = ORIGIN
    rig.tick(0.1)
    assert len(rig.missions) == 1  # nothing the rover drives changed: nothing handed on
    stored = rig.store.load()
    assert stored is not None
    assert (stored.origin_lat_deg, stored.origin_lon_deg) == (ORIGIN.lat_deg, ORIGIN.lon_deg)
    assert stored.waypoints_enu == ((2.0, 1.0),)
    rig.origin = GlobalOrigin(ORIGIN.lat_deg + 4.5e-5, ORIGIN.lon_deg, 488.0, 5.0)
    rig.tick(0.1)
    assert len(rig.missions) == 2
    assert rig.missions[-1].waypoints_enu[0][1] == pytest.approx(1.0 - 5.0035, abs=0.01)


def test_local_mission_out_of_range_of_a_new_origin_keeps_items_but_drives_nothing(
    tmp_path: Path,
) -> None:
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.upload_local([(1.0, 2.0)])
    rig.origin = GlobalOrigin(ORIGIN.lat_deg + 0.1, ORIGIN.lon_deg, 488.0, 5.0)  # ~11 km
    rig.tick(0.1)
    assert rig.missions[-1].items == rig.missions[0].items
    assert rig.missions[-1].waypoints_enu == ()


def test_global_mission_out_of_range_of_a_new_origin_keeps_items_but_drives_nothing(
    tmp_path: Path,
) -> None:
    rig = Rig(tmp_path, origin=ORIGIN)
    rig.feed(rig.gcs.count(2))
    rig.feed(rig.gcs.item_int(0, 473977419, 85455938, frame=mav.MAV_FRAME_GLOBAL))
    rig.feed(rig.gcs.item_int(1, 473978319, 85455938, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT))
    rig.origin = GlobalOrigin(ORIGIN.lat_deg + 1.0, ORIGIN.lon_deg, 488.0, 5.0)  # 111 km away
    rig.tick(0.1)
    mission = rig.missions[-1]
    assert mission.waypoints_enu == ()
    assert len(mission.items) == 2
    assert rig.store.load() == mission
