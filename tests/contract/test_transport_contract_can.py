"""The transport contract against CanTransport, on python-can's in-process ``virtual`` bus.

The peer is the rover end of the bus. It encodes and decodes frames with the
shared frame code both ends use (``neurotrack.link.canframe``, as the simulated rover
does), and none of the daemon's pairing and counter logic; the wire format itself is
pinned to fixed bytes in tests/unit/test_can_frames_pinned.py. On CAN the pose stream
is the link's heartbeat: the peer's ``start()`` sends one pose, which opens the
transport (and is not delivered: ``recv()`` yields the poses after ``open()``).
"""

from __future__ import annotations

import asyncio
import time
import uuid
from collections.abc import AsyncIterator, Callable

import can
import pytest
from neurotrack.service.canbus.transport import CanBusSettings, CanTransport
from neurotrack.service.transports.base import PoseSample, Transport, VehicleStatus

from neurotrack.geometry import Command, Pose
from neurotrack.link.canframe import CanLayout, load_frames
from neurotrack.link.clock import ScaledClock
from tests.contract.test_transport_contract import PeerCommand, TransportContract, TransportPeer


class CanRoverPeer(TransportPeer):
    """The rover end: pose frames out, VEL_CMD frames in, encoded by the shared frames."""

    pose_tolerance_m = 0.0005 + 1e-9  # 1 mm LSB, rounded
    heading_tolerance_rad = 0.00005 + 1e-9  # 0.1 mrad LSB, rounded

    def __init__(self, channel: str, ready: Callable[[], bool]) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self._ready = ready
        frames = load_frames(CanLayout())
        self.xy, self.theta, self.command = frames.pose_xy, frames.pose_theta, frames.command
        self._counter = 0
        self._stopped = False

    async def start(self) -> None:
        deadline = time.monotonic() + 10.0
        while not self._ready():  # the transport's bus must exist to hear us
            assert time.monotonic() < deadline, "the transport never opened its bus"
            await asyncio.sleep(0.005)
        await self.send_pose(Pose(0.0, 0.0, 0.0))

    async def send_pose(self, pose: Pose) -> None:
        c = self._counter
        self._counter = (c + 1) % 16
        xy = self.xy.encode({"x_m": pose.x, "y_m": pose.y}, c)
        theta = self.theta.encode({"theta_rad": pose.theta, "v_mps": 0.0, "w_rad_s": 0.0}, c)
        for frame, data in ((self.xy, xy), (self.theta, theta)):
            self.bus.send(
                can.Message(arbitration_id=frame.frame_id, is_extended_id=False, data=data)
            )

    async def next_command(self, timeout_s: float) -> PeerCommand | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.bus.recv(0.0)
            if msg is None:
                await asyncio.sleep(0.005)
                continue
            if msg.arbitration_id != self.command.frame_id:
                continue
            _, values = self.command.verify(bytes(msg.data))
            return PeerCommand(values["v_mps"], values["w_rad_s"], msg)  # ENU: w > 0 is left
        return None

    async def stop(self) -> None:
        if not self._stopped:
            self._stopped = True
            self.bus.shutdown()


class TestCanContract(TransportContract):
    @pytest.fixture
    async def pair(self) -> AsyncIterator[tuple[Transport, TransportPeer]]:
        channel = f"contract-can-{uuid.uuid4().hex[:12]}"
        transport = CanTransport(CanBusSettings("virtual", channel), clock=ScaledClock())
        peer = CanRoverPeer(channel, lambda: transport.bus is not None)
        yield transport, peer
        await transport.close()
        await peer.stop()

    async def test_enable_is_set_for_motion_and_cleared_for_a_stop(
        self, pair: tuple[Transport, TransportPeer]
    ) -> None:
        transport, peer = pair
        assert isinstance(peer, CanRoverPeer)
        opening = asyncio.create_task(transport.open())
        await peer.start()
        await asyncio.wait_for(opening, 10.0)
        await transport.send(Command(0.4, 0.0))
        await transport.send(Command(0.0, 0.0))
        enables = []
        for _ in range(2):
            got = await peer.next_command(5.0)
            assert got is not None
            enables.append(peer.command.verify(bytes(got.raw.data))[1]["enable"])
        assert enables == [1.0, 0.0]

    async def test_the_link_alive_status_is_engaged_and_named_can(
        self, pair: tuple[Transport, TransportPeer]
    ) -> None:
        transport, peer = pair
        opening = asyncio.create_task(transport.open())
        await peer.start()
        await asyncio.wait_for(opening, 10.0)
        await peer.send_pose(Pose(1.0, 2.0, 0.5))
        first = await asyncio.wait_for(transport.recv(), 5.0)
        assert isinstance(first, VehicleStatus)
        assert (first.guided, first.armed, first.mode_name) == (True, True, "CAN")
        second = await asyncio.wait_for(transport.recv(), 5.0)
        assert isinstance(second, PoseSample)
        assert second.pose == Pose(1.0, 2.0, 0.5)
