"""The MAVLink transport against the real simulator (in process, or as `neurotrack sim`)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import sys
import time
from pathlib import Path

import pytest
from neurotrack.service.mavlink.engage import EngageRefusedError
from neurotrack.service.mavlink.transport import MavlinkTransport
from neurotrack.service.transports.base import PoseSample, VehicleSteering
from neurotrack.sim.faults import Fault, FaultSchedule
from neurotrack.sim.mavlink_vehicle import VehicleConfig
from neurotrack.sim.plant import PlantConfig, Steering
from neurotrack.sim.runner import SimOptions, Simulator

from neurotrack.geometry import Command, Pose
from neurotrack.link.clock import ScaledClock
from tests.contract.test_mavlink_transport import first, wait_for
from tests.contract.test_transport_contract import mavlink_options


async def test_against_the_simulator_a_pilot_switch_to_manual_ends_engagement_for_good() -> None:
    # The simulated vehicle refuses arming (EKF start-up) while the transport retries;
    # at t = 4 s the pilot switches to MANUAL. The vehicle must stay in MANUAL.
    speedup = 2.0
    transport = MavlinkTransport(mavlink_options(auto_engage=True, engage_retry_s=0.3))
    opening = asyncio.create_task(transport.open())
    await wait_for(lambda: transport.link.local_port is not None)
    vehicle = VehicleConfig(url=f"udpout:127.0.0.1:{transport.link.local_port}",
                            arm_delay_s=100.0)
    takeover = FaultSchedule((Fault("mode_change", at_s=4.0, mode="MANUAL"),))
    sim = Simulator(SimOptions(vehicle=vehicle, faults=takeover, speedup=speedup),
                    ScaledClock(speedup))
    stop = asyncio.Event()
    running = asyncio.create_task(sim.run(stop))
    try:
        await asyncio.wait_for(opening, 30.0)
        with pytest.raises(EngageRefusedError, match="left GUIDED for MANUAL"):
            await asyncio.wait_for(transport.engage(), 30.0)
        assert sim.clock.now() >= 4.0
        assert transport.counters.extra["commands_refused"] >= 1  # it was retrying arming
        await asyncio.sleep(3.0 * 0.3)  # three retry periods
        assert sim.plant.mode == "MANUAL"
        assert not sim.plant.armed
    finally:
        stop.set()
        await asyncio.wait_for(running, 10.0)
        await transport.close()


async def test_against_the_simulator_engage_outlasts_the_vehicle_s_own_start_up() -> None:
    # The vehicle starts as ArduPilot does (--mode-reset: INITIALISING for 1.3 s, a
    # mode set then is accepted and overwritten by MANUAL) and refuses arming for 3 s:
    # auto_engage waits out INITIALISING, selects GUIDED once the vehicle is up and arms.
    speedup = 2.0
    transport = MavlinkTransport(mavlink_options(auto_engage=True, engage_retry_s=0.3))
    opening = asyncio.create_task(transport.open())
    await wait_for(lambda: transport.link.local_port is not None)
    vehicle = VehicleConfig(url=f"udpout:127.0.0.1:{transport.link.local_port}",
                            mode_reset_s=1.3, arm_delay_s=3.0)
    sim = Simulator(SimOptions(vehicle=vehicle, speedup=speedup), ScaledClock(speedup))
    stop = asyncio.Event()
    running = asyncio.create_task(sim.run(stop))
    try:
        await asyncio.wait_for(opening, 30.0)
        assert transport.vehicle_status is not None
        assert transport.vehicle_status.mode_name == "INITIALISING"
        await asyncio.wait_for(transport.engage(), 30.0)
        assert sim.clock.now() >= 3.0
        assert (sim.plant.mode, sim.plant.armed) == ("GUIDED", True)
    finally:
        stop.set()
        await asyncio.wait_for(running, 10.0)
        await transport.close()


async def test_against_the_simulator_engage_outlasts_arm_refusals_and_left_turns_left() -> None:
    transport = MavlinkTransport(mavlink_options(auto_engage=True, engage_retry_s=0.5))
    opening = asyncio.create_task(transport.open())
    await wait_for(lambda: transport.link.local_port is not None)
    sim = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "neurotrack", "sim", "--mavlink",
        f"udpout:127.0.0.1:{transport.link.local_port}", "--arm-delay", "1.5",
        "--start", "1,2,0.5", stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.PIPE,
    )
    latest: list[Pose] = []

    async def track() -> None:
        while True:
            event = await transport.recv()
            if isinstance(event, PoseSample):
                latest.append(event.pose)

    tracker = asyncio.create_task(track())
    try:
        await asyncio.wait_for(opening, 30.0)
        await asyncio.wait_for(transport.engage(), 60.0)
        assert transport.counters.extra["commands_refused"] >= 1  # arming refused at first
        await wait_for(lambda: bool(latest), what="a pose")
        start = latest[-1]
        for _ in range(40):  # 2 s of v = 0.5 m/s, w = +0.4 rad/s (left, counter-clockwise)
            await transport.send(Command(0.5, 0.4))
            await asyncio.sleep(0.05)
        end = latest[-1]
    finally:
        tracker.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await tracker
        await transport.close()
        sim.terminate()
        await asyncio.wait_for(sim.communicate(), 30.0)
    turned = math.remainder(end.theta - start.theta, 2 * math.pi)
    assert 0.3 < turned < 1.2  # ~0.8 rad commanded; the simulated actuators lag
    ahead = (end.x - start.x) * math.cos(start.theta) + (end.y - start.y) * math.sin(start.theta)
    assert ahead > 0.3  # it drove forward, not backward


async def test_against_the_simulator_pose_rate_recovers_after_a_reboot(tmp_path: Path) -> None:
    faults = tmp_path / "faults.yaml"
    faults.write_text("faults:\n  - {fault: reboot, at_s: 3.0, downtime_s: 1.0}\n")
    transport = MavlinkTransport(mavlink_options(stream_rate_hz=20.0))
    opening = asyncio.create_task(transport.open())
    await wait_for(lambda: transport.link.local_port is not None)
    sim = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "neurotrack", "sim", "--mavlink",
        f"udpout:127.0.0.1:{transport.link.local_port}", "--faults", str(faults),
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )
    stamps: list[float] = []

    async def track() -> None:
        while True:
            event = await transport.recv()
            if isinstance(event, PoseSample):
                stamps.append(event.stamp_s)

    tracker = asyncio.create_task(track())
    try:
        await asyncio.wait_for(opening, 30.0)
        await wait_for(lambda: transport.counters.extra.get("autopilot_reboots", 0) >= 1,
                       20.0, "the reboot to be noticed")
        rebooted_s = time.monotonic()
        await asyncio.sleep(2.5)
    finally:
        tracker.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await tracker
        await transport.close()
        sim.terminate()
        await asyncio.wait_for(sim.communicate(), 30.0)
    recent = [t for t in stamps if t > rebooted_s + 1.0]  # the last 1.5 s
    assert len(recent) / 1.5 > 15.0  # back near 20 Hz, not the 1 Hz a rebooted vehicle sends


@pytest.mark.parametrize(("kind", "evidence"), [
    ("car", "SERVO1_FUNCTION=26,SERVO3_FUNCTION=70"),
    ("skid", "SERVO1_FUNCTION=73,SERVO3_FUNCTION=74"),
])
async def test_against_the_simulator_the_steering_kind_comes_from_its_servo_functions(
        kind: str, evidence: str) -> None:
    speedup = 5.0
    transport = MavlinkTransport(mavlink_options())
    opening = asyncio.create_task(transport.open())
    await wait_for(lambda: transport.link.local_port is not None)
    vehicle = VehicleConfig(url=f"udpout:127.0.0.1:{transport.link.local_port}")
    sim = Simulator(SimOptions(PlantConfig(steering=Steering(kind)), vehicle, speedup=speedup),
                    ScaledClock(speedup))
    stop = asyncio.Event()
    running = asyncio.create_task(sim.run(stop))
    try:
        await asyncio.wait_for(opening, 30.0)
        steering = await first(transport, VehicleSteering, timeout_s=10.0)
        assert (steering.kind, steering.evidence) == (kind, evidence)
    finally:
        stop.set()
        await asyncio.wait_for(running, 10.0)
        await transport.close()
