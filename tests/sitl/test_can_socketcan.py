"""CAN on kernel socketcan (``vcan0``): the bus a rover really uses.

Runs only where a ``vcan0`` interface exists (``modprobe vcan; ip link add dev
vcan0 type vcan; ip link set vcan0 up``) and is skipped elsewhere; the build
machine has no kernel CAN. Both ends open their own socket on vcan0, so this
exercises the Notifier's ``loop.add_reader`` path on a real file descriptor
and the kernel's acceptance filters that the transport installs.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from neurotrack.service.canbus.transport import CanBusSettings, CanTransport
from neurotrack.service.transports.base import PoseSample
from neurotrack.sim.can_rover import CanRover, open_can_bus
from neurotrack.sim.faults import Fault, FaultSchedule
from neurotrack.sim.plant import Plant, PlantConfig

from neurotrack.geometry import Command, Pose
from neurotrack.link.clock import ScaledClock
from neurotrack.link.e2e import frame_crc

CHANNEL = "vcan0"

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.vcan,
    pytest.mark.skipif(
        not Path(f"/sys/class/net/{CHANNEL}").exists(),
        reason=f"no {CHANNEL} here (kernel CAN / the vcan module is not available)",
    ),
]


async def wait_for(predicate: Callable[[], bool], timeout_s: float = 5.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.005)


async def test_the_daemon_and_the_rover_drive_over_vcan0() -> None:
    plant = Plant(PlantConfig(start=Pose(2.0, 1.0, 0.5)), armed=True)
    rover_bus = open_can_bus("socketcan", CHANNEL)
    rover = CanRover(plant, rover_bus, pose_rate_hz=50.0, cmd_timeout_s=0.5, clock=ScaledClock())
    transport = CanTransport(CanBusSettings("socketcan", CHANNEL), open_timeout_s=5.0)
    task = asyncio.create_task(rover.run())
    try:
        async with transport:
            assert transport.bus is not None
            assert transport.bus.fileno() >= 0  # the add_reader seam, not a thread
            sample = await asyncio.wait_for(_next_pose(transport), 5.0)
            assert sample.pose.x == pytest.approx(2.0, abs=0.01)
            for _ in range(25):  # 0.5 s of forward commands
                await transport.send(Command(0.5, 0.0))
                await asyncio.sleep(0.02)
            await wait_for(lambda: rover.counters.commands_accepted >= 20)
            assert rover.counters.commands_rejected == 0
            assert plant.state.x > 2.0
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        rover_bus.shutdown()


async def test_corrupt_frames_on_vcan0_are_dropped_and_counted() -> None:
    plant = Plant(PlantConfig(), armed=True)
    rover_bus = open_can_bus("socketcan", CHANNEL)
    clock = ScaledClock()
    rover = CanRover(plant, rover_bus, pose_rate_hz=50.0, clock=clock)
    transport = CanTransport(CanBusSettings("socketcan", CHANNEL), open_timeout_s=5.0)
    task = asyncio.create_task(rover.run())
    try:
        async with transport:
            plant.faults = FaultSchedule(
                (Fault("corrupt_frames", at_s=clock.now() + 0.1, duration_s=0.2),)
            )
            await wait_for(lambda: rover.counters.frames_corrupted >= 10)
            await asyncio.sleep(0.4)  # past the window
            corrupted = rover.counters.frames_corrupted
            await wait_for(lambda: transport.counters.extra.get("crc_errors", 0) >= corrupted)
            assert transport.counters.extra["crc_errors"] == corrupted
            # and a corrupt command frame is dropped by the rover
            peer = can.Bus(interface="socketcan", channel=CHANNEL)
            try:
                bad = bytearray(8)
                bad[0] = 0x10
                bad[7] = frame_crc(0x120, bytes(bad)) ^ 0xFF  # a wrong CRC, for sure
                peer.send(can.Message(arbitration_id=0x120, is_extended_id=False, data=bad))
                await wait_for(lambda: rover.counters.crc_errors >= 1)
            finally:
                peer.shutdown()
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        rover_bus.shutdown()


async def _next_pose(transport: CanTransport) -> PoseSample:
    while True:
        event = await transport.recv()
        if isinstance(event, PoseSample):
            return event
