"""The mission client against the real mission server over a lossy in-memory link.

Both state machines run on one fake clock; every message is packed and parsed
as on a real link, delivered after a fixed latency, and dropped with a seeded
probability in each direction.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import random
from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.mission.client import (
    ClearTransfer,
    DownloadTransfer,
    MissionTransfer,
    TransferOutcome,
    UploadTransfer,
)
from neurotrack.service.mission.model import Mission, MissionItem
from neurotrack.service.mission.protocol import wire_key
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from neurotrack.service.transports.base import GlobalOrigin
from pymavlink.dialects.v20 import ardupilotmega as mav

ORIGIN = GlobalOrigin(lat_deg=-35.363262, lon_deg=149.165237, alt_m=584.0, stamp_s=0.0)


def local_items(points_ned_m: list[tuple[float, float]]) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(i, 1, 16, x, y) for i, (x, y) in enumerate(points_ned_m))


def global_items() -> tuple[MissionItem, ...]:
    home = MissionItem(0, 0, 16, -35.3632621, 149.1652374, 584.0, current=1)
    wps = [MissionItem(i, 3, 16, -35.3632621 + 1e-5 * i, 149.1652374 + 2e-5 * i, 0.0,
                       param2=0.5) for i in range(1, 6)]
    return (home, *wps)


class Net:
    """A fake clock and two MAVLink endpoints with latency and seeded loss."""

    def __init__(self, tmp_path: Path, *, seed: int = 0, loss: float = 0.0,
                 origin: GlobalOrigin | None = ORIGIN, server: bool = True) -> None:
        self.now = 0.0
        self.rng = random.Random(seed)
        self.loss = loss
        self.latency_s = 0.004
        self.queue: list[tuple[float, int, str, bytes]] = []
        self.order = itertools.count()
        self.client_mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.server_mav = mav.MAVLink(None, srcSystem=1, srcComponent=191)
        self.sent_by_client: list[str] = []
        self.drop_client_after: int | None = None
        self.store = MissionStore(tmp_path / "mission.json")
        self.missions: list[Mission] = []
        self.server = MissionServer(store=self.store, origin=lambda: origin,
                                    on_mission=self.missions.append, clock=lambda: self.now) \
            if server else None
        self.transfer: MissionTransfer | None = None

    # the client's send, and the server's ReplyLink
    def client_send(self, msg: Any) -> None:
        self.sent_by_client.append(msg.get_type())
        cut = self.drop_client_after is not None and len(self.sent_by_client) > (
            self.drop_client_after)
        self._post("server", msg.pack(self.client_mav), drop=cut)

    def send(self, msg: Any) -> None:
        self._post("client", msg.pack(self.server_mav), drop=False)

    def _post(self, dest: str, frame: bytes, *, drop: bool) -> None:
        if drop or self.rng.random() < self.loss:
            return
        heapq.heappush(self.queue, (self.now + self.latency_s, next(self.order), dest, frame))

    def kw(self) -> dict[str, Any]:
        return {"send": self.client_send, "clock": lambda: self.now}

    def run(self, transfer: MissionTransfer, *, max_s: float = 120.0) -> TransferOutcome:
        self.transfer = transfer
        transfer.start()
        for _ in range(int(max_s / 0.01)):
            if transfer.outcome is not None:
                break
            self.step(0.01)
        self.step(0.05)  # let the last frames land
        assert transfer.outcome is not None, "transfer did not end"
        return transfer.outcome

    def step(self, dt_s: float) -> None:
        self.now += dt_s
        while self.queue and self.queue[0][0] <= self.now:
            _, _, dest, frame = heapq.heappop(self.queue)
            if dest == "server" and self.server is not None:
                self.server.handle(self.server_mav.decode(bytearray(frame)), self)
            elif dest == "client" and self.transfer is not None:
                self.transfer.handle(self.client_mav.decode(bytearray(frame)))
        if self.server is not None:
            self.server.poll(self.now)
        if self.transfer is not None:
            self.transfer.poll(self.now)

    def settle(self, seconds: float) -> None:
        for _ in range(int(seconds / 0.01)):
            self.step(0.01)


def keys(items: tuple[MissionItem, ...]) -> list[tuple[object, ...]]:
    return [wire_key(it, 1e4) for it in items]


@pytest.mark.parametrize("items", [local_items([(0, 0), (10, 0), (10, 12.5)]), global_items()],
                         ids=["local", "global"])
def test_upload_then_download_returns_the_same_items(tmp_path: Path,
                                                     items: tuple[MissionItem, ...]) -> None:
    net = Net(tmp_path)
    up = net.run(UploadTransfer(items, **net.kw()))
    assert up.ok, up.reason
    assert up.resends == 0
    down = net.run(DownloadTransfer(**net.kw()))
    assert down.ok, down.reason
    assert keys(down.items) == keys(items)
    assert net.store.load() == net.server.current  # type: ignore[union-attr]


def test_upload_with_a_fifth_of_messages_lost_completes_or_fails_cleanly(tmp_path: Path) -> None:
    old = local_items([(1.0, 1.0), (2.0, 2.0)])
    new = local_items([(float(i), -float(i)) for i in range(15)])
    outcomes = []
    for seed in range(12):
        folder = tmp_path / f"seed{seed}"
        net = Net(folder, seed=seed)
        assert net.run(UploadTransfer(old, **net.kw())).ok
        before = net.server.current  # type: ignore[union-attr]
        net.loss = 0.2
        outcome = net.run(UploadTransfer(new, **net.kw()))
        net.loss = 0.0
        net.settle(12.0)  # every server timeout has fired
        current = net.server.current  # type: ignore[union-attr]
        assert not net.server.upload_in_progress  # type: ignore[union-attr]
        assert net.store.load() == current  # disk and memory agree, always
        if outcome.ok:
            assert current is not None
            assert keys(current.items) == keys(new)
        elif outcome.result is not None:  # the server said no: nothing changed
            assert current == before
        else:  # the client timed out: the server holds one whole mission, old or new
            assert current is not None
            assert keys(current.items) in (keys(old), keys(new))
        outcomes.append(outcome)
    assert sum(o.ok for o in outcomes) >= 10  # retries make loss survivable
    assert sum(o.resends for o in outcomes) > 0  # and loss really happened


def test_failed_upload_leaves_the_previous_mission_active_and_on_disk(tmp_path: Path) -> None:
    net = Net(tmp_path)
    old = local_items([(1.0, 1.0), (2.0, 2.0)])
    assert net.run(UploadTransfer(old, **net.kw())).ok
    on_disk = net.store.path.read_bytes()
    net.drop_client_after = len(net.sent_by_client) + 2  # COUNT and item 0 get through
    outcome = net.run(UploadTransfer(local_items([(5.0, 5.0)] * 4), **net.kw()))
    assert not outcome.ok
    assert outcome.result == mav.MAV_MISSION_OPERATION_CANCELLED  # the server timed out first
    assert net.server.current is not None  # type: ignore[union-attr]
    assert keys(net.server.current.items) == keys(old)  # type: ignore[union-attr]
    assert net.store.path.read_bytes() == on_disk
    assert len(net.missions) == 1


def test_client_gives_up_after_five_resends_when_nobody_answers(tmp_path: Path) -> None:
    net = Net(tmp_path, server=False)
    outcome = net.run(UploadTransfer(local_items([(1.0, 1.0)]), **net.kw()))
    assert not outcome.ok
    assert "timeout" in outcome.reason
    assert net.sent_by_client == ["MISSION_COUNT"] * 6
    assert 6 * 1.5 <= net.now < 6 * 1.5 + 0.2


def test_client_knows_at_the_first_timeout_that_nobody_has_answered(tmp_path: Path) -> None:
    net = Net(tmp_path, server=False)
    transfer = UploadTransfer(local_items([(1.0, 1.0)]), **net.kw())
    net.transfer = transfer
    transfer.start()
    net.settle(1.4)
    assert not transfer.unanswered  # still within the first wait
    net.settle(0.2)
    assert transfer.unanswered  # 1.5 s: the first resend, nothing ever heard


def test_a_server_that_answered_is_not_called_silent_after_a_lost_reply(tmp_path: Path) -> None:
    net = Net(tmp_path)
    transfer = UploadTransfer(local_items([(1.0, 1.0), (2.0, 2.0)]), **net.kw())
    net.drop_client_after = 2  # COUNT and item 0 get through, then nothing
    outcome = net.run(transfer)
    assert not outcome.ok
    assert transfer.heard_target
    assert not transfer.unanswered


def test_server_refusal_is_reported_with_its_result_and_reason(tmp_path: Path) -> None:
    net = Net(tmp_path, origin=None)
    outcome = net.run(UploadTransfer(global_items(), **net.kw()))
    assert not outcome.ok
    assert outcome.result == mav.MAV_MISSION_DENIED
    assert "MAV_MISSION_DENIED" in outcome.reason
    assert "GPS_GLOBAL_ORIGIN" in outcome.reason
    # the server's STATUSTEXT starts "mission denied: "; the reason says it once
    assert outcome.reason.startswith("MAV_MISSION_DENIED: item 1 is global")
    assert "mission denied" not in outcome.reason


def test_download_reads_mavproxy_scaled_local_items_in_metres(tmp_path: Path) -> None:
    net = Net(tmp_path)
    gcs = mav.MAVLink(None, srcSystem=250, srcComponent=190)
    assert net.server is not None
    for msg in (mav.MAVLink_mission_count_message(1, 191, 1, 0),
                mav.MAVLink_mission_item_int_message(1, 191, 0, 1, 16, 0, 1, 0, 0, 0, 0,
                                                     123_456_789, -5_000_000_0, 0, 0)):
        net.server.handle(gcs.decode(bytearray(msg.pack(gcs))), net)
    down = net.run(DownloadTransfer(**net.kw()))
    assert down.ok, down.reason
    assert (down.items[0].x, down.items[0].y) == (12.3456789, -5.0)


def test_large_local_mission_falls_back_to_float_items_and_round_trips(tmp_path: Path) -> None:
    net = Net(tmp_path)
    items = local_items([(0.0, 0.0), (900.0, -1200.5)])  # beyond what int scalings carry
    upload = UploadTransfer(items, **net.kw())
    assert upload.local_scale is None
    assert net.run(upload).ok
    down = net.run(DownloadTransfer(**net.kw()))
    assert [(it.x, it.y) for it in down.items] == [(0.0, 0.0), (900.0, -1200.5)]


def test_clear_empties_the_mission(tmp_path: Path) -> None:
    net = Net(tmp_path)
    assert net.run(UploadTransfer(local_items([(1.0, 1.0)]), **net.kw())).ok
    assert net.run(ClearTransfer(**net.kw())).ok
    assert net.server.current is not None  # type: ignore[union-attr]
    assert net.server.current.is_empty  # type: ignore[union-attr]
    down = net.run(DownloadTransfer(**net.kw()))
    assert down.ok
    assert down.items == ()


def test_replies_addressed_to_another_client_are_ignored(tmp_path: Path) -> None:
    sent: list[Any] = []
    upload = UploadTransfer(local_items([(1.0, 1.0)]), send=sent.append, clock=lambda: 0.0)
    upload.start()
    server = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    other = server.decode(bytearray(mav.MAVLink_mission_ack_message(254, 190, 0, 0).pack(server)))
    upload.handle(other)
    assert not upload.done
    stranger = mav.MAVLink(None, srcSystem=1, srcComponent=1)  # the autopilot, not the daemon
    upload.handle(stranger.decode(bytearray(
        mav.MAVLink_mission_ack_message(255, 190, 0, 0).pack(stranger))))
    assert not upload.done


def test_legacy_mission_request_is_answered_with_a_float_mission_item() -> None:
    sent: list[Any] = []
    items = local_items([(1.5, -2.25)])
    upload = UploadTransfer(items, send=sent.append, clock=lambda: 0.0)
    upload.start()
    server = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    upload.handle(server.decode(bytearray(
        mav.MAVLink_mission_request_message(255, 190, 0, 0).pack(server))))
    assert sent[-1].get_type() == "MISSION_ITEM"
    assert (sent[-1].x, sent[-1].y) == (1.5, -2.25)


def test_items_out_of_order_are_refused_before_sending() -> None:
    items = local_items([(1.0, 1.0), (2.0, 2.0)])
    with pytest.raises(ValueError, match=r"seq 0\.\.n-1"):
        UploadTransfer((items[1], dataclasses.replace(items[0], seq=1)),
                       send=lambda _m: None, clock=lambda: 0.0)


# --- the CLI's pure helpers ---------------------------------------------------------------


def test_compare_works_at_wire_precision() -> None:
    from neurotrack.service.cli.upload import compare

    sent = local_items([(1.0, 2.0), (3.0, 4.0)])
    assert compare(sent, sent, 1e4) is None
    assert compare(sent, local_items([(1.0, 2.0), (3.00001, 4.0)]), 1e4) is None  # < 1e-4 m
    differs = compare(sent, local_items([(1.0, 2.0), (3.001, 4.0)]), 1e4)
    assert differs is not None
    assert differs.startswith("item 1:")
    assert compare(sent, sent[:1], 1e4) == "1 items came back for 2 sent"


def test_describe_prints_local_items_in_enu_like_our_files() -> None:
    from neurotrack.service.cli.upload import describe

    text = describe(local_items([(10.0, 2.5)]))  # NED: 10 m north, 2.5 m east
    assert "x 2.500 m east  y 10.000 m north" in text
    assert describe(()) == "mission is empty"
    assert "home" in describe(global_items())


def test_cli_refuses_bad_timeouts_and_targets_before_any_io(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from neurotrack.service.cli import upload as upload_cli

    mission = tmp_path / "m.csv"
    mission.write_text("x,y\n1,2\n")
    assert upload_cli.main("upload", [str(mission), "--timeout-s", "0"]) == 2
    assert "--timeout-s: want a number of seconds > 0, got '0'" in capsys.readouterr().err
    assert upload_cli.main("mission", ["clear", "--target", "1/999"]) == 2
    assert "the component id 0..255" in capsys.readouterr().err
    assert upload_cli.main("mission", ["download", "--retries", "-1"]) == 2
    assert "--retries must be >= 0" in capsys.readouterr().err


EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "square_local.yaml"


def test_a_to_url_without_a_scheme_exits_2_with_the_right_spelling(
        capsys: pytest.CaptureFixture[str]) -> None:
    from neurotrack.service.cli.upload import main

    status = main("upload", [str(EXAMPLE), "--to", "127.0.0.1:14560"])
    assert status == 2
    err = capsys.readouterr().err
    assert ("argument --to: '127.0.0.1:14560': has no scheme; did you mean "
            "udpout:127.0.0.1:14560") in err


@pytest.mark.parametrize("command", [["status"], ["mission", "download"], ["mission", "clear"]])
def test_every_client_command_refuses_a_url_without_a_scheme_the_same_way(
        command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    from neurotrack.cli import main

    assert main([*command, "--to", "127.0.0.1:14560"]) == 2
    err = capsys.readouterr().err
    assert ("argument --to: '127.0.0.1:14560': has no scheme; did you mean "
            "udpout:127.0.0.1:14560") in err


def test_a_signing_key_that_is_not_a_key_exits_2_naming_the_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from neurotrack.service.cli.upload import main

    key = tmp_path / "short.key"
    key.write_text("abcd\n")
    status = main("upload", [str(EXAMPLE), "--signing-key", str(key)])
    assert status == 2
    assert f"{key}: holds 4 hex digits" in capsys.readouterr().err


def test_a_daemon_refusal_names_the_item_where_the_file_has_it() -> None:
    from neurotrack.service.mission.files import parse_file

    text = "frame: global\nwaypoints:\n  - [-35.36, 149.16]\n  - [-35.3601, 149.16]\n"
    mission = parse_file(text, "yaml", "m.yaml")  # item 0 is the home the reader adds
    reason = "MAV_MISSION_DENIED: item 2 is global but the origin is not known yet"
    assert mission.in_file_terms(reason) == (
        "MAV_MISSION_DENIED: item 2 (line 4) is global but the origin is not known yet")
