"""The asyncio MAVLink link on real sockets, a pty and loopback peers: every wire,
heartbeats, handlers, clean shutdown. (URL parsing is pure: tests/unit/test_mavlink_url.py.)"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest
from neurotrack.service.mavlink.link import MavlinkLink, MavlinkLinkError
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from tests.virtual_time import run_virtual

# ---------------------------------------------------------------------- helpers


async def poll(conn: Any, want: Callable[[Any], bool], timeout_s: float = 5.0) -> Any:
    """Read a mavutil connection (non-blocking) until a message matches."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_msg()
        if msg is None:
            await asyncio.sleep(0.005)
        elif want(msg):
            return msg
    raise AssertionError(f"no matching message within {timeout_s} s")


async def until(condition: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        await asyncio.sleep(0.005)


def fd_count() -> int:
    return len(os.listdir("/proc/self/fd"))


def named(name: bytes) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == name.decode()


# ------------------------------------------------------------------------ wires


async def test_udpin_replies_to_every_peer_it_has_heard_from() -> None:
    async with MavlinkLink("udpin:127.0.0.1:0", name="gcs") as link:
        peers = [mavutil.mavlink_connection(f"udpout:127.0.0.1:{link.local_port}",
                                            source_system=255, source_component=c)
                 for c in (190, 191)]
        try:
            for peer in peers:
                peer.mav.heartbeat_send(6, 8, 0, 0, 0)
            await until(lambda: link.counters["messages_received"] == 2)
            link.send(link.mav.named_value_float_encode(0, b"NT_TEST", 2.5))
            for peer in peers:
                msg = await poll(peer, named(b"NT_TEST"))
                assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
        finally:
            for peer in peers:
                peer.close()


async def test_udpin_answers_a_new_peer_s_very_first_message() -> None:
    def answer(msg: Any, link: MavlinkLink) -> None:
        if msg.get_type() == "MISSION_COUNT":
            link.send(link.mav.mission_request_int_encode(255, 190, 0, 0))

    async with MavlinkLink("udpin:127.0.0.1:0", name="gcs", heartbeat_rate_hz=0) as link:
        link.add_handler(answer)
        peer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{link.local_port}",
                                          source_system=255, source_component=190)
        try:
            peer.mav.mission_count_send(1, 191, 1, 0)  # no heartbeat first
            reply = await poll(peer, lambda m: m.get_type() == "MISSION_REQUEST_INT")
            assert reply.seq == 0
        finally:
            peer.close()


async def test_udpin_drops_and_counts_what_it_cannot_send_before_any_peer() -> None:
    async with MavlinkLink("udpin:127.0.0.1:0", name="gcs", heartbeat_rate_hz=0) as link:
        link.send(link.mav.named_value_float_encode(0, b"NT_TEST", 1.0))
        assert link.counters["send_dropped_no_peer"] == 1


async def test_udpout_sends_to_its_address_and_reads_the_replies() -> None:
    server = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = server.port.getsockname()[1]
    got: list[Any] = []
    try:
        async with MavlinkLink(f"udpout:127.0.0.1:{port}", name="ap") as link:
            link.add_handler(lambda m, _l: got.append(m))
            beat = await poll(server, lambda m: m.get_type() == "HEARTBEAT")
            assert (beat.type, beat.autopilot) == (18, 8)  # ONBOARD_CONTROLLER, INVALID
            server.mav.named_value_float_send(0, b"REPLY", 7.0)
            await until(lambda: any(m.get_type() == "NAMED_VALUE_FLOAT" for m in got))
    finally:
        server.close()


async def test_tcpin_and_tcp_talk_to_each_other() -> None:
    got_in: list[Any] = []
    got_out: list[Any] = []
    async with MavlinkLink("tcpin:127.0.0.1:0", name="srv", source_component=1) as srv:
        srv.add_handler(lambda m, _l: got_in.append(m))
        async with MavlinkLink(f"tcp:127.0.0.1:{srv.local_port}", name="cli") as cli:
            cli.add_handler(lambda m, _l: got_out.append(m))
            await until(lambda: any(m.get_type() == "HEARTBEAT" for m in got_in))
            srv.send(srv.mav.named_value_float_encode(0, b"DOWN", 1.0))
            await until(lambda: any(m.get_type() == "NAMED_VALUE_FLOAT" for m in got_out))
            assert got_out[-1].get_srcComponent() == 1


async def test_tcp_reconnects_when_the_server_comes_back() -> None:
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    got: list[Any] = []
    async with MavlinkLink(f"tcp:127.0.0.1:{port}", name="cli") as cli:
        await until(lambda: cli.counters["connect_failures"] >= 1)
        async with MavlinkLink(f"tcpin:127.0.0.1:{port}", name="srv") as srv:
            srv.add_handler(lambda m, _l: got.append(m))
            await until(lambda: bool(got), timeout_s=10.0)
        assert cli.counters["connects"] == 1


async def test_serial_port_is_read_and_written_on_the_event_loop() -> None:
    master, slave = os.openpty()
    os.set_blocking(master, False)
    device = os.ttyname(slave)
    parser = mavlink2.MAVLink(None)
    peer = mavlink2.MAVLink(None, 1, 1)
    got: list[Any] = []
    try:
        async with MavlinkLink(f"serial:{device}:57600", name="ser") as link:
            link.add_handler(lambda m, _l: got.append(m))
            os.write(master, peer.named_value_float_encode(0, b"UP", 3.0).pack(peer))
            await until(lambda: bool(got))
            assert got[0].name == "UP"
            link.send(link.mav.named_value_float_encode(0, b"DOWN", 4.0))
            received: list[Any] = []

            def read() -> bool:
                with contextlib.suppress(BlockingIOError):
                    received.extend(parser.parse_buffer(os.read(master, 4096)) or [])
                return any(m.get_type() == "NAMED_VALUE_FLOAT" for m in received)

            await until(read)
    finally:
        os.close(master)
        os.close(slave)


async def test_opening_an_address_in_use_fails_naming_the_url() -> None:
    async with MavlinkLink("udpin:127.0.0.1:0", name="first") as first:
        url = f"udpin:127.0.0.1:{first.local_port}"
        second = MavlinkLink(url, name="second")
        with pytest.raises(MavlinkLinkError, match=f"cannot open {url}"):
            await second.open()
        await second.close()


# ------------------------------------------------------------- handlers, shutdown


async def test_a_failing_handler_is_counted_and_the_others_still_run() -> None:
    got: list[Any] = []

    def broken(_m: Any, _l: MavlinkLink) -> None:
        raise RuntimeError("boom")

    async with MavlinkLink("udpin:127.0.0.1:0", name="x") as link:
        link.add_handler(broken)
        link.add_handler(lambda m, _l: got.append(m))
        peer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{link.local_port}")
        try:
            peer.mav.heartbeat_send(6, 8, 0, 0, 0)
            await until(lambda: bool(got))
        finally:
            peer.close()
        assert link.counters["handler_errors"] == 1


async def test_garbage_is_counted_and_does_not_stop_the_next_message() -> None:
    got: list[Any] = []
    async with MavlinkLink("udpin:127.0.0.1:0", name="x") as link:
        link.add_handler(lambda m, _l: got.append(m))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.sendto(b"\x00\x01not mavlink at all", ("127.0.0.1", link.local_port))
            peer = mavlink2.MAVLink(None, 9, 9)
            sock.sendto(peer.heartbeat_encode(6, 8, 0, 0, 0).pack(peer),
                        ("127.0.0.1", link.local_port))
            await until(lambda: bool(got))
        finally:
            sock.close()
        assert link.counters["bad_data"] >= 1
        assert got[0].get_srcSystem() == 9


async def test_close_is_idempotent_releases_the_socket_and_stops_the_heartbeat() -> None:
    before_fds, before_tasks = fd_count(), asyncio.all_tasks()
    link = MavlinkLink("udpin:127.0.0.1:0", name="x")
    await link.open()
    assert fd_count() == before_fds + 1
    await link.close()
    await link.close()
    assert fd_count() == before_fds
    assert {t for t in asyncio.all_tasks() - before_tasks if not t.done()} == set()
    link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 0))
    assert link.counters["send_while_closed"] == 1
    with pytest.raises(MavlinkLinkError, match="was closed"):
        await link.open()


def test_heartbeat_is_sent_at_the_configured_rate() -> None:
    # On virtual time (tests/virtual_time.py): the link's 10 Hz timer and our 1.05 s
    # wait run on the same loop clock, which a busy machine does not move; on the real
    # clock this counted 8..12 beats and still failed under load.
    server = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    port = server.port.getsockname()[1]

    async def main() -> None:
        async with MavlinkLink(f"udpout:127.0.0.1:{port}", name="x", heartbeat_rate_hz=10.0):
            await asyncio.sleep(1.05)

    try:
        run_virtual(main)
        beats = 0
        while (msg := server.recv_msg()) is not None:  # loopback: queued when sent
            beats += msg.get_type() == "HEARTBEAT"
        assert beats == 11  # one at open, then one every 0.1 s up to 1.0 s
    finally:
        server.close()


