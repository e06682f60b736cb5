"""The simulator's MAVLink vehicle keeps ArduPilot Rover's rules, seen from a companion.

Each test runs the simulator in this event loop, talking over a real UDP socket
on 127.0.0.1 to a test-side pymavlink connection that plays the companion
(sysid 1, compid 191). The sim clock runs 10x faster than real time; every
assertion about time is in simulated seconds (time_boot_ms, the plant clock).
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import math
import socket
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from neurotrack.sim.ardupilot_rules import statustext_chunks
from neurotrack.sim.faults import Fault, FaultSchedule
from neurotrack.sim.mavlink_vehicle import VehicleConfig
from neurotrack.sim.plant import PlantConfig, Steering
from neurotrack.sim.runner import SimOptions, Simulator
from pymavlink import mavutil

from neurotrack.geometry import Pose
from neurotrack.link.clock import ScaledClock
from neurotrack.rover import RoverLimits, RoverParams

mavlink: Any = mavutil.mavlink
SPEEDUP = 10.0
MASK_VX_YAWRATE = 1511  # BODY_NED: ignore position, vz, accel, yaw; use vx, vy, yaw_rate
GUIDED = 15
MANUAL = 0
INITIALISING = 16
KEY = bytes(range(32))


@dataclass
class Companion:
    """The test side: a udpin pymavlink connection on an ephemeral port."""

    conn: Any
    texts: list[tuple[int, int, str]] = field(default_factory=list)  # (id, chunk_seq, text)

    @property
    def port(self) -> int:
        port: int = self.conn.port.getsockname()[1]
        return port

    async def recv(
        self, kind: str | set[str], timeout_s: float, cond: Callable[[Any], bool] = lambda m: True
    ) -> Any:
        """The next message of ``kind`` meeting ``cond``, or None after ``timeout_s`` real s."""
        kinds = {kind} if isinstance(kind, str) else kind
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for _ in range(1000):
                msg = self.conn.recv_msg()
                if msg is None:
                    break
                if msg.get_type() == "STATUSTEXT":
                    self.texts.append((msg.id, msg.chunk_seq, msg.text))
                if msg.get_type() in kinds and cond(msg):
                    return msg
            await asyncio.sleep(0.001)
        return None

    def drain(self) -> None:
        """Discard everything already queued (keeping STATUSTEXT chunks)."""
        for _ in range(100_000):
            msg = self.conn.recv_msg()
            if msg is None:
                return
            if msg.get_type() == "STATUSTEXT":
                self.texts.append((msg.id, msg.chunk_seq, msg.text))

    async def collect(self, kind: str, real_s: float) -> list[Any]:
        """All messages of ``kind`` within ``real_s`` real seconds."""
        out: list[Any] = []
        deadline = time.monotonic() + real_s
        while time.monotonic() < deadline:
            msg = await self.recv(kind, deadline - time.monotonic())
            if msg is not None:
                out.append(msg)
        return out

    async def command(self, command: int, *params: float, target: tuple[int, int] = (1, 1)) -> Any:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.conn.mav.command_long_send(target[0], target[1], command, 0, *p)
        ack = await self.recv("COMMAND_ACK", 5.0, lambda m: m.command == command)
        assert ack is not None, f"no COMMAND_ACK for command {command}"
        return ack

    def request_message(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE without waiting for its ACK (the reply may come first)."""
        self.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id,
                                        0, 0, 0, 0, 0, 0)

    def setpoint(
        self, vx: float = 0.0, yaw_rate: float = 0.0, *, mask: int = MASK_VX_YAWRATE,
        frame: int = 8, vy: float = 0.0, yaw: float = 0.0, target: tuple[int, int] = (1, 1),
    ) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            0, target[0], target[1], frame, mask, 0, 0, 0, vx, vy, 0, 0, 0, 0, yaw, yaw_rate
        )

    def text_seen(self, fragment: str) -> bool:
        return fragment in reassemble(self.texts)

    async def wait_text(self, fragment: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.text_seen(fragment):
                return True
            await self.recv("NONE", 0.01)
        return self.text_seen(fragment)


def reassemble(chunks: list[tuple[int, int, str]]) -> str:
    """STATUSTEXT chunks -> texts joined by newlines (id 0 = a text on its own)."""
    texts: list[str] = []
    pending: dict[int, list[str]] = {}
    for text_id, _seq, text in chunks:
        if text_id == 0:
            texts.append(text)
        else:
            pending.setdefault(text_id, []).append(text)
    texts += ["".join(parts) for parts in pending.values()]
    return "\n".join(texts)


@dataclass
class Rig:
    sim: Simulator
    companion: Companion

    @property
    def t_s(self) -> float:
        return self.sim.clock.now()

    async def sleep_sim(self, sim_s: float) -> None:
        await asyncio.sleep(sim_s / SPEEDUP)

    async def engage(self) -> None:
        """GUIDED and armed, confirmed from the HEARTBEAT."""
        ack = await self.companion.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack = await self.companion.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        hb = await self.companion.recv(
            "HEARTBEAT", 3.0, lambda m: m.custom_mode == GUIDED and m.base_mode & 128
        )
        assert hb is not None


def _options(port: int, **vehicle: Any) -> SimOptions:
    faults = vehicle.pop("faults", FaultSchedule())
    start = vehicle.pop("start", Pose(0.0, 0.0, 0.0))
    steering = vehicle.pop("steering", Steering())
    limits = RoverLimits(3.0, 4.0, 2.0, 8.0)
    plant = PlantConfig(RoverParams(lag_k=20.0, limits=limits), 200.0, start, steering=steering)
    config = VehicleConfig(url=f"udpout:127.0.0.1:{port}", **vehicle)
    return SimOptions(plant, config, faults=faults, speedup=SPEEDUP)


@pytest.fixture
async def rig_factory() -> AsyncIterator[Callable[..., Any]]:
    running: list[tuple[asyncio.Event, asyncio.Task[None], Companion]] = []

    async def make(**vehicle: Any) -> Rig:
        conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=1, source_component=191
        )
        companion = Companion(conn)
        if vehicle.pop("companion_signs", False):
            conn.setup_signing(KEY, sign_outgoing=True)
        sim = Simulator(_options(companion.port, **vehicle), ScaledClock(SPEEDUP))
        stop = asyncio.Event()
        task = asyncio.create_task(sim.run(stop))
        running.append((stop, task, companion))
        hb = await companion.recv("HEARTBEAT", 5.0)  # the link is up; udpin now replies
        assert hb is not None, "the simulator sent no HEARTBEAT"
        return Rig(sim, companion)

    yield make
    for stop, task, companion in running:
        stop.set()
        await asyncio.wait_for(task, 10.0)
        companion.conn.close()


async def test_heartbeat_is_a_ground_rover_from_1_1_with_mode_and_armed_bit(
    rig_factory: Any,
) -> None:
    rig = await rig_factory()
    hb = await rig.companion.recv("HEARTBEAT", 5.0)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == mavlink.MAV_TYPE_GROUND_ROVER
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == MANUAL
    assert not hb.base_mode & 128
    await rig.engage()


async def test_heartbeat_comes_at_1hz(rig_factory: Any) -> None:
    rig = await rig_factory()
    beats = await rig.companion.collect("HEARTBEAT", 4.5 / SPEEDUP * 1.0)
    assert 3 <= len(beats) <= 6, len(beats)


async def test_unknown_mode_is_refused_with_failed(rig_factory: Any) -> None:
    rig = await rig_factory()
    ack = await rig.companion.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 2)  # 2 is no Rover mode
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert rig.sim.plant.mode == "MANUAL"


async def test_arm_refused_during_ekf_startup(rig_factory: Any) -> None:
    rig = await rig_factory(arm_delay_s=4.0)
    ack = await rig.companion.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert await rig.companion.wait_text("Arm: AHRS", 2.0)
    assert not rig.sim.plant.armed
    await rig.sleep_sim(max(0.0, 4.2 - rig.t_s))
    ack = await rig.companion.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert rig.sim.plant.armed


async def test_streams_start_at_1hz(rig_factory: Any) -> None:
    rig = await rig_factory()
    msgs = await rig.companion.collect("LOCAL_POSITION_NED", 5.0 / SPEEDUP)
    stamps = [m.time_boot_ms for m in msgs]
    assert len(stamps) >= 3
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert all(950 <= g <= 1100 for g in gaps), gaps


async def test_gps_global_origin_comes_only_when_asked(rig_factory: Any) -> None:
    rig = await rig_factory()
    assert await rig.companion.recv("GPS_GLOBAL_ORIGIN", 2.5 / SPEEDUP) is None
    rig.companion.request_message(49)
    assert await rig.companion.recv("GPS_GLOBAL_ORIGIN", 2.0) is not None


async def test_reboot_is_refused_while_armed_and_done_when_disarmed(rig_factory: Any) -> None:
    rig = await rig_factory()
    await rig.engage()
    ack = await rig.companion.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert rig.sim.plant.boot_count == 0
    await rig.companion.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    ack = await rig.companion.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert rig.sim.plant.boot_count == 1
    rig.companion.drain()
    hb = await rig.companion.recv("HEARTBEAT", 5.0)
    assert hb is not None
    assert (hb.custom_mode, hb.base_mode & 128) == (MANUAL, 0)


async def test_message_interval_of_40hz_is_honoured(rig_factory: Any) -> None:
    rig = await rig_factory()
    ack = await rig.companion.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 25_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    msgs = await rig.companion.collect("LOCAL_POSITION_NED", 2.0 / SPEEDUP)
    stamps = [m.time_boot_ms for m in msgs][2:]
    rate_hz = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-3)
    assert 36.0 <= rate_hz <= 41.0, rate_hz


async def test_message_interval_above_40hz_is_denied_with_ardupilots_text(
        rig_factory: Any) -> None:
    """SCHED_LOOP_RATE 50 (Rover's default): 50 Hz is too fast, as on ArduPilot SITL."""
    rig = await rig_factory()
    ack = await rig.companion.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 20_000)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert await rig.companion.wait_text(
        "Requested rate for message ID 32 too fast. Increase SCHED_LOOP_RATE", 2.0)
    msgs = await rig.companion.collect("LOCAL_POSITION_NED", 2.5 / SPEEDUP)
    assert len(msgs) <= 3  # still 1 Hz


async def test_a_faster_sched_loop_rate_grants_a_faster_stream(rig_factory: Any) -> None:
    rig = await rig_factory(sched_loop_rate_hz=100)  # at most 1000 / (1250 // 100) = 83 Hz
    ack = await rig.companion.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 20_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    ack = await rig.companion.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 11_000)
    assert ack.result == mavlink.MAV_RESULT_DENIED


async def test_rates_reset_after_reboot(rig_factory: Any) -> None:
    reboot = Fault("reboot", at_s=3.0, downtime_s=1.0)
    rig = await rig_factory(faults=FaultSchedule((reboot,)), start=Pose(2.0, 1.0, 0.5))
    await rig.engage()
    ack = await rig.companion.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 25_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    fast = await rig.companion.collect("LOCAL_POSITION_NED", 0.5 / SPEEDUP)
    assert len(fast) >= 8
    await rig.sleep_sim(max(0.0, 4.5 - rig.t_s))
    rig.companion.drain()
    hb = await rig.companion.recv("HEARTBEAT", 3.0)
    assert hb.custom_mode == MANUAL
    assert not hb.base_mode & 128
    slow = await rig.companion.collect("LOCAL_POSITION_NED", 3.0 / SPEEDUP)
    stamps = [m.time_boot_ms for m in slow]
    assert 2 <= len(stamps) <= 4, stamps
    assert stamps[0] < 3000  # time_boot_ms restarted at the reboot
    assert (rig.sim.plant.state.x, rig.sim.plant.state.y) == pytest.approx((2.0, 1.0))


async def test_setpoint_outside_guided_is_silently_ignored(rig_factory: Any) -> None:
    rig = await rig_factory()
    ack = await rig.companion.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # armed, but in MANUAL
    for _ in range(10):
        rig.companion.setpoint(1.0, 0.0)
        await rig.sleep_sim(0.1)
    reply = await rig.companion.recv({"COMMAND_ACK", "STATUSTEXT"}, 0.1)
    assert reply is None
    assert abs(rig.sim.plant.state.v) < 1e-9
    assert rig.sim.plant.state.x == 0.0


async def test_setpoint_without_acc_ignore_moves_nothing_and_yields_the_statustext(
    rig_factory: Any,
) -> None:
    rig = await rig_factory()
    await rig.engage()
    rig.companion.setpoint(1.0, 0.0, mask=MASK_VX_YAWRATE & ~(0b111 << 6))
    assert await rig.companion.wait_text(
        "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask", 2.0
    )
    chunks = [c for c in rig.companion.texts if c[0] != 0]
    assert [c[1] for c in chunks] == [0, 1]
    assert chunks[0][2] == "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IG"
    assert chunks[1][2] == "NORE in mask"
    assert len({c[0] for c in chunks}) == 1
    await rig.sleep_sim(0.5)
    assert rig.sim.plant.state.x == 0.0


async def test_frame_12_body_frd_is_dropped(rig_factory: Any) -> None:
    rig = await rig_factory()
    await rig.engage()
    for _ in range(5):
        rig.companion.setpoint(1.0, 0.0, frame=12)
        await rig.sleep_sim(0.1)
    await rig.sleep_sim(0.3)
    assert rig.sim.plant.state.x == 0.0
    assert reassemble(rig.companion.texts) == ""


async def test_vy_ignore_alone_kills_velocity(rig_factory: Any) -> None:
    rig = await rig_factory()
    await rig.engage()
    for _ in range(10):
        rig.companion.setpoint(1.0, 0.5, mask=MASK_VX_YAWRATE | 16)
        await rig.sleep_sim(0.1)
    state = rig.sim.plant.state
    assert math.hypot(state.x, state.y) < 1e-6  # no translation
    assert state.theta < -0.2  # the yaw rate alone was used: turned right on the spot


async def test_speed_is_clamped_to_wp_speed(rig_factory: Any) -> None:
    rig = await rig_factory(wp_speed_mps=1.0)
    await rig.engage()
    for _ in range(20):
        rig.companion.setpoint(2.5, 0.0)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.v == pytest.approx(1.0, abs=1e-3)


async def test_negative_vx_with_yaw_rate_reverses(rig_factory: Any) -> None:
    rig = await rig_factory()
    await rig.engage()
    for _ in range(10):
        rig.companion.setpoint(-0.5, 0.0)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.v == pytest.approx(-0.5, abs=1e-3)
    assert rig.sim.plant.state.x < -0.2


async def test_velocity_only_setpoint_turns_to_the_velocity_vector_instead_of_reversing(
    rig_factory: Any,
) -> None:
    rig = await rig_factory()  # facing east (NED yaw 90 deg)
    await rig.engage()
    for _ in range(40):  # LOCAL_NED velocity due south, yaw and yaw_rate both ignored
        rig.companion.setpoint(-0.5, 0.0, mask=MASK_VX_YAWRATE | 2048, frame=1)
        await rig.sleep_sim(0.1)
    state = rig.sim.plant.state
    assert state.v == pytest.approx(0.5, abs=1e-3)  # it drives forward ...
    assert state.theta == pytest.approx(-math.pi / 2, abs=0.05)  # ... having turned south


async def test_positive_yaw_rate_turns_clockwise(rig_factory: Any) -> None:
    rig = await rig_factory()
    await rig.engage()
    first = await rig.companion.recv("ATTITUDE", 3.0)
    for _ in range(10):
        rig.companion.setpoint(0.5, 0.4)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.theta < -0.2  # ENU theta decreases
    assert rig.sim.plant.state.w == pytest.approx(-0.4, abs=1e-3)
    later = await rig.companion.recv("ATTITUDE", 3.0, lambda m: m.time_boot_ms > first.time_boot_ms)
    assert later.yaw > first.yaw + 0.2  # NED yaw increases
    assert later.yawspeed == pytest.approx(0.4, abs=1e-3)


async def test_no_setpoint_for_3s_stops_the_rover_with_statustext(rig_factory: Any) -> None:
    rig = await rig_factory()
    await rig.engage()
    for _ in range(10):
        rig.companion.setpoint(1.0, 0.0)
        await rig.sleep_sim(0.1)
    last_s = rig.t_s
    await rig.sleep_sim(2.5)
    assert rig.sim.plant.state.v == pytest.approx(1.0, abs=1e-3)  # still going at 2.5 s
    assert not rig.companion.text_seen("target not received")
    assert await rig.companion.wait_text("target not received last 3secs, stopping", 2.0)
    await rig.sleep_sim(1.0)
    assert rig.sim.plant.state.v == pytest.approx(0.0, abs=1e-6)
    assert rig.t_s - last_s >= 3.0


async def test_setpoints_are_ignored_until_the_ekf_origin_is_set(rig_factory: Any) -> None:
    rig = await rig_factory(origin_delay_s=3.0)
    await rig.engage()
    rig.companion.request_message(49)
    assert await rig.companion.recv("GPS_GLOBAL_ORIGIN", 1.0 / SPEEDUP) is None
    rig.companion.setpoint(1.0, 0.0)
    await rig.sleep_sim(0.3)
    assert rig.sim.plant.state.x == 0.0
    await rig.sleep_sim(max(0.0, 3.1 - rig.t_s))
    rig.companion.request_message(49)
    origin = await rig.companion.recv("GPS_GLOBAL_ORIGIN", 5.0)
    assert origin is not None
    assert origin.latitude == round(-35.363262 * 1e7)
    for _ in range(5):
        rig.companion.setpoint(1.0, 0.0)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.x > 0.1


@pytest.mark.parametrize("target", [(2, 1), (1, 191)], ids=["other_sysid", "other_compid"])
async def test_setpoint_for_another_target_is_not_acted_on(
    rig_factory: Any, target: tuple[int, int]
) -> None:
    rig = await rig_factory()
    await rig.engage()
    for _ in range(10):
        rig.companion.setpoint(1.0, 0.0, target=target)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.x == 0.0
    rig.companion.setpoint(1.0, 0.0, target=(0, 0))  # broadcast is for everyone
    await rig.sleep_sim(0.3)
    assert rig.sim.plant.state.x > 0.0


async def test_unsigned_setpoint_is_ignored_when_signing(rig_factory: Any) -> None:
    rig = await rig_factory(signing_key=KEY)
    ack_before = await rig.companion.recv("COMMAND_ACK", 0.05)
    assert ack_before is None
    rig.companion.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, GUIDED,
                                             0, 0, 0, 0, 0)
    assert await rig.companion.recv("COMMAND_ACK", 0.5) is None  # unsigned: not even acked
    assert rig.sim.plant.mode == "MANUAL"
    rig.companion.conn.setup_signing(KEY, sign_outgoing=True)
    await rig.engage()  # signed: accepted
    rig.companion.conn.mav.signing.sign_outgoing = False
    for _ in range(5):
        rig.companion.setpoint(1.0, 0.0)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.x == 0.0
    assert rig.sim.vehicle is not None
    assert rig.sim.vehicle.counters.get("setpoint_accepted", 0) == 0


async def test_telemetry_is_ned_and_global_position_is_from_home(rig_factory: Any) -> None:
    rig = await rig_factory(start=Pose(3.0, 5.0, 0.3), home_lat_deg=47.0, home_lon_deg=8.0)
    lpn = await rig.companion.recv("LOCAL_POSITION_NED", 3.0)
    att = await rig.companion.recv("ATTITUDE", 3.0)
    gpi = await rig.companion.recv("GLOBAL_POSITION_INT", 3.0)
    assert (lpn.x, lpn.y) == pytest.approx((5.0, 3.0), abs=1e-5)  # north, east
    assert att.yaw == pytest.approx(math.pi / 2 - 0.3, abs=1e-6)
    assert gpi.lat > 47.0 * 1e7
    assert gpi.lon > 8.0 * 1e7
    assert gpi.lat == pytest.approx(47.0 * 1e7 + 5.0 / 111_200 * 1e7, abs=20)


def test_a_text_of_exactly_100_characters_ends_with_an_empty_chunk() -> None:
    assert statustext_chunks("x" * 50) == [b"x" * 50]
    assert statustext_chunks("y" * 100) == [b"y" * 50, b"y" * 50, b""]
    assert statustext_chunks("z" * 51) == [b"z" * 50, b"z"]


async def test_pose_dropout_stops_pose_messages_but_not_the_heartbeat(rig_factory: Any) -> None:
    dropout = Fault("pose_dropout", at_s=1.0, duration_s=4.0)
    rig = await rig_factory(faults=FaultSchedule((dropout,)))
    ack = await rig.companion.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 100_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    await rig.sleep_sim(max(0.0, 1.5 - rig.t_s))
    rig.companion.drain()
    window = await rig.companion.collect("LOCAL_POSITION_NED", 2.0 / SPEEDUP)
    assert [m for m in window if 1000 < m.time_boot_ms < 5000] == []
    assert await rig.companion.recv("HEARTBEAT", 2.0) is not None
    after = await rig.companion.recv("LOCAL_POSITION_NED", 5.0, lambda m: m.time_boot_ms >= 5000)
    assert after is not None


async def test_corrupt_frames_fault_makes_every_frame_fail_its_crc(rig_factory: Any) -> None:
    corrupt = Fault("corrupt_frames", at_s=0.0, duration_s=3.0, probability=1.0)
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=191)
    port = conn.port.getsockname()[1]
    sim = Simulator(_options(port, faults=FaultSchedule((corrupt,))), ScaledClock(SPEEDUP))
    stop = asyncio.Event()
    task = asyncio.create_task(sim.run(stop))
    try:
        # Judged on the simulator's clock, not a real-time window (which a loaded machine
        # stretches past the fault's end): whatever is read before sim time 2.5 s was sent
        # before it, inside the fault.
        good, bad = 0, 0
        deadline = time.monotonic() + 10.0
        while sim.clock.now() < 2.5 and time.monotonic() < deadline:
            msg = conn.recv_msg()
            if msg is None:
                await asyncio.sleep(0.001)
            elif msg.get_type() == "BAD_DATA":
                bad += 1
            else:
                good += 1
        assert good == 0
        assert bad > 0
        companion = Companion(conn)
        assert await companion.recv("HEARTBEAT", 5.0) is not None  # clean again after 3 s
    finally:
        stop.set()
        await asyncio.wait_for(task, 10.0)
        conn.close()


async def test_burst_loss_of_setpoints_lets_the_guided_timeout_stop_the_rover(
    rig_factory: Any,
) -> None:
    rig = await rig_factory()
    await rig.engage()
    start = rig.t_s
    loss = Fault("burst_loss", at_s=start + 1.0, duration_s=5.0, probability=1.0)
    rig.sim.plant.faults = FaultSchedule((loss,))
    while rig.t_s < start + 5.0:
        rig.companion.setpoint(1.0, 0.0)
        await rig.sleep_sim(0.1)
    assert rig.sim.plant.state.v == pytest.approx(0.0, abs=1e-6)
    assert rig.sim.plant.state.x == pytest.approx(4.0, abs=0.4)  # ~1 s driving + 3 s timeout


async def test_a_mode_set_during_start_up_can_be_overwritten_when_start_up_ends(
    rig_factory: Any,
) -> None:
    # A start-up of 6 sim s (0.6 real s): the mode is set inside it even when a loaded
    # machine delays this test by a few hundred milliseconds (2 s was too short).
    reset_s = 6.0
    rig = await rig_factory(mode_reset_s=reset_s)
    hb = await rig.companion.recv("HEARTBEAT", 3.0)
    assert hb.custom_mode == INITIALISING  # starting, as ArduPilot reports it
    ack = await rig.companion.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    assert rig.t_s < reset_s, f"the mode was set after the start-up, at t={rig.t_s:.2f} s"
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # the ACK says yes ...
    assert rig.sim.plant.mode == "GUIDED"
    await rig.sleep_sim(max(0.0, reset_s + 0.5 - rig.t_s))
    rig.companion.drain()
    hb = await rig.companion.recv("HEARTBEAT", 3.0)
    assert hb.custom_mode == MANUAL  # ... but the vehicle came up in its boot mode
    await rig.engage()  # a retry after start-up sticks
    await rig.sleep_sim(1.0)
    assert rig.sim.plant.mode == "GUIDED"


async def test_a_rebooting_vehicle_is_silent_for_its_downtime(rig_factory: Any) -> None:
    reboot = Fault("reboot", at_s=2.0, downtime_s=5.0)
    rig = await rig_factory(faults=FaultSchedule((reboot,)))
    await rig.sleep_sim(max(0.0, 2.3 - rig.t_s))
    rig.companion.drain()  # everything sent before the reboot
    drained_s = rig.t_s
    assert 2.0 < drained_s < 6.0, f"drained at t={drained_s:.2f} s, not early in the downtime"
    # The next heartbeat, on the simulator's clock: none until the downtime is over
    # (not a real-time window, which a loaded machine stretches past it).
    assert await rig.companion.recv("HEARTBEAT", 5.0) is not None
    assert rig.t_s >= 7.0, f"a heartbeat at t={rig.t_s:.2f} s, inside the downtime"


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@pytest.mark.parametrize(
    ("sim_scheme", "companion_scheme", "kind"),
    [("udpin", "udpout", socket.SOCK_DGRAM), ("tcpin", "tcp", socket.SOCK_STREAM)],
)
async def test_the_vehicle_serves_listening_connection_strings_like_an_autopilot(
    sim_scheme: str, companion_scheme: str, kind: int
) -> None:
    port = _free_port(kind)
    options = _options(port)  # its udpout URL is replaced below
    vehicle = dataclasses.replace(options.vehicle, url=f"{sim_scheme}:127.0.0.1:{port}")
    sim = Simulator(dataclasses.replace(options, vehicle=vehicle), ScaledClock(SPEEDUP))
    stop = asyncio.Event()
    task = asyncio.create_task(sim.run(stop))
    conn = mavutil.mavlink_connection(
        f"{companion_scheme}:127.0.0.1:{port}", source_system=1, source_component=191
    )
    try:
        companion = Companion(conn)
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0)  # a listening autopilot answers whoever spoke
        assert await companion.recv("HEARTBEAT", 5.0) is not None
        ack = await companion.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        stop.set()
        await asyncio.wait_for(task, 10.0)
        conn.close()


async def _param(rig: Rig, name: str, index: int = -1) -> Any:
    rig.companion.conn.mav.param_request_read_send(1, 1, name.encode("ascii"), index)
    return await rig.companion.recv(
        "PARAM_VALUE", 1.0, lambda m: index >= 0 or m.param_id.rstrip("\x00") == name)


@pytest.mark.parametrize(("kind", "servo1", "servo3"), [("car", 26, 70), ("skid", 73, 74)])
async def test_a_car_or_skid_answers_the_servo_functions_that_tell_them_apart(
        rig_factory: Any, kind: str, servo1: int, servo3: int) -> None:
    # ardurover --model rover: SERVO1_FUNCTION 26 (GroundSteering), SERVO3_FUNCTION 70;
    # --model rover-skid: 73 and 74 (ThrottleLeft/Right); FRAME_CLASS 1 on both.
    rig = await rig_factory(steering=Steering(kind))
    one = await _param(rig, "SERVO1_FUNCTION")
    three = await _param(rig, "SERVO3_FUNCTION")
    frame = await _param(rig, "FRAME_CLASS")
    assert (one.param_value, three.param_value, frame.param_value) == (servo1, servo3, 1)
    assert one.param_count == 3
    by_index = await _param(rig, "", one.param_index)
    assert by_index.param_id.rstrip("\x00") == "SERVO1_FUNCTION"


async def test_a_parameter_the_vehicle_lacks_gets_no_answer(rig_factory: Any) -> None:
    car = await rig_factory(steering=Steering("car"))
    assert await _param(car, "NO_SUCH_PARAM") is None
    unknown = await rig_factory()  # the default: a vehicle that answers no parameters
    assert await _param(unknown, "SERVO1_FUNCTION") is None


async def test_home_position_comes_once_when_the_origin_is_set(rig_factory: Any) -> None:
    rig = await rig_factory(origin_delay_s=2.0)
    home = await rig.companion.recv("HOME_POSITION", 4.0 / SPEEDUP + 1.0)
    assert home is not None
    assert rig.t_s >= 2.0
    assert (home.latitude, home.longitude) == (-353632620, 1491652370)
    assert await rig.companion.recv("HOME_POSITION", 3.0 / SPEEDUP) is None  # once
    rig.companion.request_message(242)
    assert await rig.companion.recv("HOME_POSITION", 2.0) is not None  # and when asked


async def test_a_mission_upload_to_the_vehicle_is_answered_unsupported_not_left_waiting(
        rig_factory: Any) -> None:
    rig = await rig_factory()
    rig.companion.conn.mav.mission_count_send(1, 1, 3, 0)
    ack = await rig.companion.recv("MISSION_ACK", 2.0)
    assert ack is not None
    assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (1, 191)
