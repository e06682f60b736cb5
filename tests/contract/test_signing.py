"""MAVLink 2 signing: with a key, only correctly signed traffic reaches the daemon.

The daemon side is a real :class:`MavlinkLink` feeding a real ``MissionServer``;
the ground station is a pymavlink ``mavutil`` connection signed with the right
key, a wrong key, or not at all.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.transport import MavlinkTransport
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from neurotrack.service.transports.base import PoseSample, TransportError
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.geometry import Pose
from tests.contract.test_transport_contract import FakeAutopilot, mavlink_options

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))


class Daemon:
    """A signed udpin link with a mission server and a recorder behind it."""

    def __init__(self, tmp_path: Path) -> None:
        self.link = MavlinkLink("udpin:127.0.0.1:0", name="gcs", signing_key=KEY)
        self.missions: list[Any] = []
        self.server = MissionServer(
            store=MissionStore(tmp_path / "mission.json"), origin=lambda: None,
            on_mission=self.missions.append, clock=time.monotonic,
        )
        self.seen: list[Any] = []
        self.link.add_handler(self.server.handle)
        self.link.add_handler(lambda m, _l: self.seen.append(m))

    def gcs(self, key: bytes | None) -> Any:
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.link.local_port}", source_system=255, source_component=190
        )
        if key is not None:
            conn.setup_signing(key, sign_outgoing=True)
        return conn


@pytest.fixture
async def daemon(tmp_path: Path) -> AsyncIterator[Daemon]:
    d = Daemon(tmp_path)
    await d.link.open()
    yield d
    await d.link.close()


async def read_until(
    conn: Any, want: Callable[[Any], bool], timeout_s: float, daemon: Daemon
) -> Any | None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        daemon.server.poll(time.monotonic())
        msg = conn.recv_msg()
        if msg is None:
            await asyncio.sleep(0.005)
        elif want(msg):
            return msg
    return None


def is_type(*kinds: str) -> Callable[[Any], bool]:
    return lambda m: m.get_type() in kinds


async def upload(conn: Any, daemon: Daemon, timeout_s: float) -> Any | None:
    """A two-item local mission upload; returns the MISSION_ACK or None."""
    conn.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    conn.mav.mission_count_send(1, 191, 2, 0)
    points = [(0, 0), (100_000, 25_000)]  # NED [1e-4 m]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = await read_until(conn, is_type("MISSION_REQUEST_INT", "MISSION_ACK"), 0.2, daemon)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg
        x, y = points[msg.seq]
        conn.mav.mission_item_int_send(1, 191, msg.seq, 1, 16, 0, 1, 0, 0, 0, 0, x, y, 0, 0)
    return None


async def test_a_correctly_signed_mission_upload_is_accepted(daemon: Daemon) -> None:
    conn = daemon.gcs(KEY)
    try:
        ack = await upload(conn, daemon, timeout_s=10.0)
    finally:
        conn.close()
    assert ack is not None
    assert ack.type == mavlink2.MAV_MISSION_ACCEPTED
    assert ack.get_signed()  # the daemon signs its replies
    assert len(daemon.missions) == 1
    assert daemon.link.counters["rejected_unsigned"] == 0


async def test_an_unsigned_mission_upload_is_refused_and_counted(daemon: Daemon) -> None:
    conn = daemon.gcs(None)
    try:
        ack = await upload(conn, daemon, timeout_s=1.0)
    finally:
        conn.close()
    assert ack is None
    assert daemon.missions == []
    assert daemon.seen == []
    assert daemon.link.counters["rejected_unsigned"] >= 2  # heartbeat + MISSION_COUNT at least


async def test_a_mission_upload_signed_with_a_wrong_key_is_refused_and_counted(
    daemon: Daemon,
) -> None:
    conn = daemon.gcs(WRONG_KEY)
    try:
        ack = await upload(conn, daemon, timeout_s=1.0)
    finally:
        conn.close()
    assert ack is None
    assert daemon.seen == []
    assert daemon.link.counters["rejected_bad_signature"] >= 2


@pytest.mark.parametrize(("key", "accepted"), [(None, False), (WRONG_KEY, False), (KEY, True)])
async def test_a_mode_command_reaches_handlers_only_when_correctly_signed(
    daemon: Daemon, key: bytes | None, accepted: bool
) -> None:
    conn = daemon.gcs(key)
    try:
        conn.mav.command_long_send(1, 191, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + (5.0 if accepted else 0.5)
        while not daemon.seen and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
    finally:
        conn.close()
    commands = [m for m in daemon.seen if m.get_type() == "COMMAND_LONG"]
    assert bool(commands) == accepted
    if not accepted:
        refused = (daemon.link.counters["rejected_unsigned"]
                   + daemon.link.counters["rejected_bad_signature"])
        assert refused == 1


async def test_a_replayed_signed_frame_is_refused(daemon: Daemon) -> None:
    signer = mavlink2.MAVLink(None, 255, 190)
    signer.signing.secret_key, signer.signing.sign_outgoing = KEY, True
    signer.signing.link_id = 7
    signer.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    frame = signer.command_long_encode(1, 191, 176, 0, 1, 15, 0, 0, 0, 0, 0).pack(signer)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(2):
            sock.sendto(frame, ("127.0.0.1", daemon.link.local_port))
        deadline = time.monotonic() + 5.0
        while daemon.link.counters["rejected_bad_signature"] < 1 and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
    finally:
        sock.close()
    assert len(daemon.seen) == 1
    assert daemon.link.counters["rejected_bad_signature"] == 1


async def test_unsigned_radio_status_is_the_one_message_allowed_through(daemon: Daemon) -> None:
    conn = daemon.gcs(None)
    try:
        conn.mav.radio_status_send(200, 190, 100, 80, 70, 0, 0)
        deadline = time.monotonic() + 5.0
        while not daemon.seen and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
    finally:
        conn.close()
    assert [m.get_type() for m in daemon.seen] == ["RADIO_STATUS"]


async def test_a_signed_transport_ignores_an_unsigned_autopilot() -> None:
    transport = MavlinkTransport(mavlink_options(signing_key=KEY, open_timeout_s=1.0))
    peer = FakeAutopilot(lambda: transport.link.local_port)
    try:
        opening = asyncio.create_task(transport.open())
        await peer.start()
        with pytest.raises(TransportError, match="no HEARTBEAT"):
            await opening
        assert transport.link.counters["rejected_unsigned"] >= 1
    finally:
        await transport.close()
        await peer.stop()


async def test_a_signed_transport_takes_poses_from_a_signed_autopilot() -> None:
    transport = MavlinkTransport(mavlink_options(signing_key=KEY))
    peer = FakeAutopilot(lambda: transport.link.local_port, signing_key=KEY)
    try:
        opening = asyncio.create_task(transport.open())
        await peer.start()
        await asyncio.wait_for(opening, 10.0)
        await peer.send_pose(Pose(2.0, 3.0, 0.5))
        async with asyncio.timeout(5.0):
            while not isinstance(event := await transport.recv(), PoseSample):
                pass
        assert (event.pose.x, event.pose.y) == pytest.approx((2.0, 3.0))
    finally:
        await transport.close()
        await peer.stop()


async def test_a_signing_udpin_link_replies_only_to_peers_that_signed(daemon: Daemon) -> None:
    stranger, friend = daemon.gcs(None), daemon.gcs(KEY)
    try:
        for conn in (stranger, friend):
            conn.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        deadline = time.monotonic() + 5.0
        while not daemon.seen and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        daemon.link.send(daemon.link.mav.named_value_float_encode(0, b"NT_STATE", 1.0))
        got = await read_until(friend, is_type("NAMED_VALUE_FLOAT"), 5.0, daemon)
        leaked = await read_until(stranger, is_type("NAMED_VALUE_FLOAT"), 0.5, daemon)
    finally:
        stranger.close()
        friend.close()
    assert got is not None
    assert got.get_signed()
    assert leaked is None
