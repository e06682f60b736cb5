"""The MAVLink link as a stranger sees it, over real loopback UDP: a handler fault is
contained per message and answered with the protocol's refusal; the reply table
keeps the autopilot whatever strangers send (issue 10, findings 5 and 6)."""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import time
from collections.abc import AsyncIterator
from typing import Any

import pytest
from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.transport import MavlinkTransport
from neurotrack.service.mavlink.wire import MAX_UDP_PEERS, MAX_UNTRUSTED_PEERS
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.contract.test_transport_contract import mavlink_options


class Peer:
    """A UDP socket speaking MAVLink 2 as (sysid, compid)."""

    def __init__(self, port: int, sysid: int, compid: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = port
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mav.MAVLink(None)

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.port))

    def heartbeat(self) -> None:
        self.send(mav.MAVLink_heartbeat_message(10, 3, 0, 0, 0, 3))

    def received(self) -> list[Any]:
        out = []
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                return out
            out.extend(self.parser.parse_buffer(data) or [])

    def close(self) -> None:
        self.sock.close()


async def settle(link: MavlinkLink, sent_before: int, want: int) -> None:
    """Until the link has accepted ``want`` more messages (bounded, event-driven)."""
    deadline = time.monotonic() + 10.0
    while link.counters["messages_received"] < sent_before + want:
        assert time.monotonic() < deadline, link.counters
        await asyncio.sleep(0.005)


@pytest.fixture
async def link() -> AsyncIterator[MavlinkLink]:
    lk = MavlinkLink("udpin:127.0.0.1:0", name="autopilot", heartbeat_rate_hz=0.0,
                     trusted=lambda m: (m.get_srcSystem(), m.get_srcComponent()) == (1, 1))
    await lk.open()
    yield lk
    await lk.close()


async def test_strangers_from_many_ports_never_evict_the_autopilot(link: MavlinkLink) -> None:
    port = link.local_port
    assert port is not None
    autopilot = Peer(port, 1, 1)
    strangers = [Peer(port, 200, 1) for _ in range(MAX_UDP_PEERS + MAX_UNTRUSTED_PEERS + 4)]
    try:
        autopilot.heartbeat()
        await settle(link, 0, 1)
        for round_ in range(3):
            before = link.counters["messages_received"]
            for s in strangers:
                s.heartbeat()
            await settle(link, before, len(strangers))
            link.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 4))
            await asyncio.sleep(0.05)
            assert len(autopilot.received()) == 1, f"round {round_}: autopilot evicted"
        # Strangers get replies too, but only the most recently heard few.
        replied = sum(bool(s.received()) for s in strangers)
        assert replied <= MAX_UNTRUSTED_PEERS
    finally:
        for p in (autopilot, *strangers):
            p.close()


async def test_a_stranger_that_keeps_talking_stays_in_the_table(link: MavlinkLink) -> None:
    # LRU with refresh: the first stranger heard, heard again every round, is kept.
    port = link.local_port
    assert port is not None
    first, others = Peer(port, 200, 1), [Peer(port, 201, 1) for _ in range(3)]
    try:
        for _ in range(MAX_UNTRUSTED_PEERS):
            before = link.counters["messages_received"]
            for p in others:
                p.heartbeat()
            await settle(link, before, len(others))
            first.heartbeat()  # heard first of all, and again after the newcomers
            await settle(link, before, len(others) + 1)
            others.append(Peer(port, 201, 1))
        link.send(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 4))
        await asyncio.sleep(0.05)
        assert len(first.received()) == 1
    finally:
        for p in (first, *others):
            p.close()


async def test_a_handler_fault_is_refused_counted_and_logged_once(
        link: MavlinkLink, caplog: pytest.LogCaptureFixture) -> None:
    def broken(msg: Any, _link: MavlinkLink) -> None:
        if msg.get_type() == "COMMAND_LONG":
            raise OverflowError("cannot convert float infinity to integer")

    link.add_handler(broken)
    port = link.local_port
    assert port is not None
    gcs = Peer(port, 255, 190)
    try:
        with caplog.at_level(logging.ERROR, logger="neurotrack.service.mavlink.link"):
            for _ in range(200):
                gcs.send(mav.MAVLink_command_long_message(1, 191, 224, 0, math.inf, 0, 0, 0,
                                                          0, 0, 0))
            await settle(link, 0, 200)
            await asyncio.sleep(0.05)
        acks = [m for m in gcs.received() if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 200
        assert {(a.command, a.result, a.target_system) for a in acks} == {
            (224, mav.MAV_RESULT_FAILED, 255)}
        assert link.counters["handler_errors"] == 200
        faults = [r for r in caplog.records if "failed on COMMAND_LONG" in r.getMessage()]
        assert len(faults) == 1
        assert faults[0].exc_info is not None
    finally:
        gcs.close()


async def test_a_command_for_someone_else_that_faults_gets_no_answer(link: MavlinkLink) -> None:
    link.add_handler(lambda m, _l: 1 / 0)
    port = link.local_port
    assert port is not None
    gcs = Peer(port, 255, 190)
    try:
        gcs.send(mav.MAVLink_command_long_message(7, 1, 224, 0, 1, 0, 0, 0, 0, 0, 0))
        await settle(link, 0, 1)
        await asyncio.sleep(0.05)
        assert gcs.received() == []
        assert link.counters["handler_errors"] == 1
    finally:
        gcs.close()


def test_an_attitude_with_an_infinite_yaw_is_a_rejected_pose_not_a_fault() -> None:
    transport = MavlinkTransport(mavlink_options())
    ap = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    bad = mav.MAVLink_attitude_message(1000, 0, 0, math.inf, 0, 0, 0).pack(ap)
    position = mav.MAVLink_local_position_ned_message(1000, 1, 2, 0, 0, 0, 0).pack(ap)
    assert transport.link.feed(bytes(bad))
    assert transport.link.feed(bytes(position))
    assert transport.link.counters["handler_errors"] == 0
    assert transport.counters.poses_rejected == 1
    assert transport.counters.poses_received == 0
