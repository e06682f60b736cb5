"""SITL over CAN on python-can's ``virtual`` bus: the daemon's CanTransport and the sim's CanRover.

Both ends are the real objects, in one process and one event loop; the bus is
python-can's in-process ``virtual`` interface (each test on its own channel).
The rover-side checks drive :meth:`CanRover.tick` with a manual clock so they
are deterministic; the end-to-end ones run the rover's own loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import uuid
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from neurotrack.service.canbus.transport import CanBusSettings, CanTransport
from neurotrack.service.config import load_config
from neurotrack.service.control.safety import State
from neurotrack.service.daemon import Daemon
from neurotrack.service.mission.model import Mission, build_mission
from neurotrack.service.mission.protocol import MissionItem
from neurotrack.service.transports.base import PoseSample, TransportError, VehicleStatus
from neurotrack.sim.can_rover import CanRover, open_can_bus
from neurotrack.sim.faults import Fault, FaultSchedule
from neurotrack.sim.plant import Plant, PlantConfig, StepRecord

from neurotrack.geometry import Command, Pose
from neurotrack.link.canframe import CanLayout
from neurotrack.link.clock import FakeClock, ScaledClock
from neurotrack.link.e2e import frame_crc
from tests.small_missions import SMALL_MISSION_EDITS

pytestmark = pytest.mark.sitl

CMD_ID = 0x120


def channel_name() -> str:
    return f"nt-can-{uuid.uuid4().hex[:12]}"


def make_plant(faults: tuple[Fault, ...] = (), start: Pose | None = None) -> Plant:
    config = PlantConfig(start=start or Pose(0.0, 0.0, 0.0))
    return Plant(config, FaultSchedule(faults), armed=True)


def command_frame(v: float, w: float, enable: int, counter: int) -> can.Message:
    """A VEL_CMD built by hand (little-endian int16 at 0.001, enable bit 32)."""
    data = bytearray(8)
    data[0:2] = round(v / 0.001).to_bytes(2, "little", signed=True)
    data[2:4] = round(w / 0.001).to_bytes(2, "little", signed=True)
    data[4] = enable & 1
    data[6] = counter & 0x0F
    data[7] = frame_crc(CMD_ID, bytes(data))
    return can.Message(arbitration_id=CMD_ID, is_extended_id=False, data=bytes(data))


@pytest.fixture
def no_leaked_threads() -> Iterator[None]:
    before = set(threading.enumerate())
    yield
    pause = threading.Event()
    for _ in range(50):  # bounded: 50 x 0.02 s
        extra = [
            t for t in threading.enumerate() if t not in before and t.name.startswith("Notifier")
        ]
        if not extra:
            return
        pause.wait(0.02)
    pytest.fail(f"leaked CAN reader threads: {extra}")


@pytest.fixture
def bus() -> Iterator[can.BusABC]:
    b = open_can_bus("virtual", channel_name())
    yield b
    b.shutdown()


def demand_now(plant: Plant, now_s: float) -> Command:
    """The command the plant applies from ``now_s`` on (commands take effect at the next step)."""
    plant.advance_to(now_s + 1.5 * plant.dt_s)
    return plant.demand


async def wait_for(predicate: Callable[[], bool], timeout_s: float = 5.0) -> None:
    """Poll ``predicate`` every 5 ms until it holds or ``timeout_s`` (real) passes."""
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.005)


# -- the rover on its own ---------------------------------------------------------


def test_the_rover_stops_if_no_valid_command_arrives_within_the_timeout(bus: can.BusABC) -> None:
    clock = FakeClock()
    plant = make_plant()
    rover = CanRover(plant, bus, pose_rate_hz=50.0, cmd_timeout_s=0.5, clock=clock)
    rover.on_frame(command_frame(1.0, 0.2, enable=1, counter=0))
    peak_v = 0.0
    for k in range(1, 51):  # 1 s at 50 Hz; the last valid command was at t = 0
        clock.set(k * 0.02)
        rover.tick(clock.now())
        peak_v = max(peak_v, plant.state.v)
        if k * 0.02 < 0.5:
            assert not rover.timed_out
        # A corrupt command (bad CRC) does not keep the rover going.
        bad = command_frame(1.0, 0.2, enable=1, counter=k % 16)
        bad.data[0] ^= 0x01
        rover.on_frame(bad)
    assert rover.timed_out
    assert rover.counters.command_timeouts == 1
    assert rover.counters.crc_errors == 50
    assert demand_now(plant, clock.now()) == Command(0.0, 0.0)
    assert peak_v > 0.8  # it was driving at (nearly) 1 m/s when the timeout hit
    for k in range(51, 201):  # 3 more seconds, still no valid command
        clock.set(k * 0.02)
        rover.tick(clock.now())
    assert abs(plant.state.v) < 1e-3
    assert abs(plant.state.w) < 1e-3


def test_a_valid_command_after_the_timeout_drives_the_rover_again(bus: can.BusABC) -> None:
    clock = FakeClock()
    plant = make_plant()
    rover = CanRover(plant, bus, cmd_timeout_s=0.2, clock=clock)
    clock.set(0.5)
    rover.tick(clock.now())
    assert rover.timed_out
    rover.on_frame(command_frame(0.5, 0.0, enable=1, counter=0))
    assert not rover.timed_out
    assert demand_now(plant, clock.now()) == Command(0.5, 0.0)


def test_enable_zero_stops_the_rover_whatever_v_and_w_say(bus: can.BusABC) -> None:
    clock = FakeClock()
    plant = make_plant()
    rover = CanRover(plant, bus, clock=clock)
    rover.on_frame(command_frame(1.0, 0.5, enable=1, counter=0))
    assert demand_now(plant, clock.now()) == Command(1.0, 0.5)
    clock.set(0.1)
    rover.on_frame(command_frame(1.0, 0.5, enable=0, counter=1))
    assert demand_now(plant, clock.now()) == Command(0.0, 0.0)
    assert rover.counters.commands_accepted == 2


def test_a_corrupt_or_repeated_command_frame_is_dropped_and_counted_by_the_rover(
    bus: can.BusABC,
) -> None:
    clock = FakeClock()
    plant = make_plant()
    rover = CanRover(plant, bus, clock=clock)
    rover.on_frame(command_frame(0.3, 0.0, enable=1, counter=5))
    flipped = command_frame(1.9, 0.0, enable=1, counter=6)
    flipped.data[7] ^= 0x80
    rover.on_frame(flipped)
    rover.on_frame(command_frame(1.9, 0.0, enable=1, counter=5))  # replayed counter
    short = command_frame(1.9, 0.0, enable=1, counter=6)
    short.data = short.data[:7]
    short.dlc = 7
    rover.on_frame(short)
    assert demand_now(plant, clock.now()) == Command(0.3, 0.0)
    c = rover.counters
    assert (c.commands_accepted, c.crc_errors, c.counter_repeats, c.malformed_frames) == (
        1,
        1,
        1,
        1,
    )
    clock.set(0.1)
    rover.on_frame(command_frame(0.4, 0.0, enable=1, counter=9))  # a gap: accepted
    assert demand_now(plant, clock.now()) == Command(0.4, 0.0)
    assert c.counter_gaps == 1


def test_the_rover_is_silent_and_deaf_while_rebooting_then_drives_again(bus: can.BusABC) -> None:
    clock = FakeClock()
    plant = make_plant(faults=(Fault("reboot", at_s=0.1, downtime_s=0.5),))
    rover = CanRover(plant, bus, clock=clock)
    for k in range(16):  # t = 0 .. 0.3 s
        clock.set(k * 0.02)
        rover.tick(clock.now())
    assert rover.counters.poses_sent == 6  # t = 0 .. 0.1; silent from the reboot on
    rover.on_frame(command_frame(0.5, 0.0, enable=1, counter=0))
    assert rover.counters.ignored_while_down == 1
    for k in range(16, 41):  # t = 0.32 .. 0.8 s: back up at 0.6
        clock.set(k * 0.02)
        rover.tick(clock.now())
    assert rover.counters.poses_sent == 6 + 11  # t = 0.6 .. 0.8
    assert plant.armed
    rover.on_frame(command_frame(0.5, 0.0, enable=1, counter=0))
    assert demand_now(plant, clock.now()) == Command(0.5, 0.0)


# -- daemon transport against the rover ------------------------------------------


@pytest.fixture
async def linked(
    no_leaked_threads: None,
) -> AsyncIterator[tuple[CanTransport, CanRover, FakeClock]]:
    channel = channel_name()
    clock = FakeClock()
    rover_bus = open_can_bus("virtual", channel)
    rover = CanRover(make_plant(), rover_bus, clock=clock)
    transport = CanTransport(CanBusSettings("virtual", channel), open_timeout_s=5.0)
    loop = asyncio.get_running_loop()
    notifier = can.Notifier(rover_bus, [rover.on_frame], timeout=0.05, loop=loop)
    opener = asyncio.create_task(transport.open())
    try:
        for _ in range(500):  # publish until the transport has heard a pose (bounded)
            rover.tick(clock.now())
            await asyncio.sleep(0.01)
            if opener.done():
                break
        await opener
        yield transport, rover, clock
    finally:
        opener.cancel()
        await transport.close()
        notifier.stop(timeout=1.0)
        rover_bus.shutdown()


async def drain(transport: CanTransport) -> list[PoseSample | VehicleStatus]:
    events: list[PoseSample | VehicleStatus] = []
    while not transport._queue.empty():
        event = await transport.recv()
        assert isinstance(event, PoseSample | VehicleStatus)
        events.append(event)
    return events


async def test_the_transport_reports_link_alive_then_poses_from_the_rover(
    linked: tuple[CanTransport, CanRover, FakeClock],
) -> None:
    transport, rover, clock = linked
    first = await asyncio.wait_for(transport.recv(), 5.0)
    assert isinstance(first, VehicleStatus)
    assert first.engaged
    assert first.mode_name == "CAN"
    clock.advance(0.02)
    rover.tick(clock.now())  # the pose that opened the link is not delivered; this one is
    pose = await asyncio.wait_for(transport.recv(), 5.0)
    assert isinstance(pose, PoseSample)
    assert pose.pose == Pose(0.0, 0.0, 0.0)


async def test_a_corrupt_pose_frame_is_dropped_and_counted_by_the_daemon(
    linked: tuple[CanTransport, CanRover, FakeClock],
) -> None:
    transport, rover, clock = linked
    await drain(transport)
    received = transport.counters.poses_received
    # Corrupt every frame the rover sends for the next second of its time.
    t0 = clock.now()
    rover.plant.faults = FaultSchedule((Fault("corrupt_frames", at_s=t0, duration_s=1.0),))
    sent = rover.counters.frames_corrupted
    for k in range(1, 26):
        clock.set(t0 + k * 0.02)
        rover.tick(clock.now())
    corrupted = rover.counters.frames_corrupted - sent
    assert corrupted == 50  # two frames per pose, probability 1
    c = transport.counters
    await wait_for(lambda: c.poses_rejected >= corrupted)
    assert c.poses_rejected == corrupted
    assert c.poses_received == received  # not one pose got through
    assert c.extra["crc_errors"] == corrupted  # every flipped bit is caught by the CRC
    # After the fault the poses flow again.
    for k in range(26, 30):
        clock.set(t0 + 1.0 + k * 0.02)
        rover.tick(clock.now())
    await wait_for(lambda: c.poses_received > received)


async def test_commands_from_the_transport_drive_the_rover(
    linked: tuple[CanTransport, CanRover, FakeClock],
) -> None:
    transport, rover, clock = linked
    await transport.send(Command(0.6, -0.3))
    await wait_for(lambda: rover.counters.commands_accepted == 1)
    assert demand_now(rover.plant, rover.clock.now()) == Command(0.6, -0.3)
    clock.advance(0.1)
    await transport.send(Command(0.0, 0.0))
    await wait_for(lambda: rover.counters.commands_accepted == 2)
    assert demand_now(rover.plant, rover.clock.now()) == Command(0.0, 0.0)
    assert transport.counters.commands_sent == 2
    assert rover.counters.commands_rejected == 0


async def test_open_gives_up_with_a_clear_error_when_no_pose_arrives(
    no_leaked_threads: None,
) -> None:
    transport = CanTransport(CanBusSettings("virtual", channel_name()), open_timeout_s=0.2)
    with pytest.raises(TransportError, match=r"no valid pose frames \(POSE_XY\+POSE_THETA\)"):
        async with transport:
            pass
    assert not transport.is_open


async def test_recv_on_a_closed_transport_raises_instead_of_hanging(
    linked: tuple[CanTransport, CanRover, FakeClock],
) -> None:
    transport, _, _ = linked
    await drain(transport)
    waiter = asyncio.create_task(transport.recv())
    await asyncio.sleep(0.01)
    await transport.close()
    with pytest.raises(TransportError, match="closed"):
        await asyncio.wait_for(waiter, 2.0)


def test_udp_multicast_is_refused_outside_a_private_namespace(tmp_path: Path) -> None:
    from neurotrack.service.canbus.transport import check_multicast_is_private

    machine = tmp_path / "machine"  # what /sys/class/net lists on a networked host
    private = tmp_path / "private"  # ... and inside `ip netns exec` of a fresh namespace
    for folder, devices in ((machine, ("lo", "eth0", "wlan0")), (private, ("lo",))):
        folder.mkdir()
        for device in devices:
            (folder / device).touch()
    with pytest.raises(TransportError, match=r"non-loopback devices \(eth0, wlan0\)"):
        check_multicast_is_private("udp_multicast", net_dir=str(machine))
    with pytest.raises(ValueError, match="private network namespace"):
        open_can_bus("udp_multicast", "239.74.163.2", net_dir=str(machine))
    check_multicast_is_private("udp_multicast", net_dir=str(private))
    check_multicast_is_private("virtual", net_dir=str(machine))  # others are not affected


async def test_the_rover_loop_runs_and_stops_cleanly_on_cancel(no_leaked_threads: None) -> None:
    channel = channel_name()
    rover_bus = open_can_bus("virtual", channel)
    clock = ScaledClock(speedup=10.0)
    rover = CanRover(make_plant(), rover_bus, pose_rate_hz=50.0, cmd_timeout_s=0.5, clock=clock)
    transport = CanTransport(CanBusSettings("virtual", channel), open_timeout_s=5.0)
    task = asyncio.create_task(rover.run())
    try:
        async with transport:
            await wait_for(lambda: transport.counters.poses_received >= 40)
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        rover_bus.shutdown()
    assert rover.counters.poses_sent >= 40
    assert rover.timed_out  # nobody commanded it for 0.8 s (sim) > 0.5 s
    assert math.isclose(rover.plant.state.v, 0.0, abs_tol=1e-9)


# -- the whole daemon against the CAN rover ---------------------------------------

MISSION = [(5.0, 0.0), (5.0, 5.0), (0.0, 5.0), (0.0, 1.0)]  # ENU metres: a square, left turns
WAYPOINT_TOLERANCE_M = 0.5
SPEEDUP = 4.0  # as the MAVLink SITL: pose timeouts (0.3 s sim) stay above load hiccups


def _local_mission(points_enu: list[tuple[float, float]]) -> Mission:
    items = [  # MAV_FRAME_LOCAL_NED (1), NAV_WAYPOINT (16): x north, y east
        MissionItem(seq=i, frame=1, command=16, x=north, y=east)
        for i, (east, north) in enumerate(points_enu)
    ]
    return build_mission(items, None, 1e4)


@dataclass
class CanSitl:
    """The real daemon and the sim CanRover on one virtual bus, one event loop."""

    daemon: Daemon
    rover: CanRover
    truth: list[StepRecord]
    stop: asyncio.Event
    task: asyncio.Task[int]

    async def wait_state(self, state: State, timeout_s: float) -> None:
        await wait_for(lambda: self.daemon.state is state or self.task.done(), timeout_s)
        assert not self.task.done(), f"the daemon ended early: {self.task.result()}"

    async def wait_mission_complete(self, timeout_s: float) -> None:
        """Until the daemon holds because the mission is done (a stale-pose hold resumes)."""
        control = self.daemon.control
        await wait_for(
            lambda: (
                (self.daemon.state is State.HOLDING and control.reason == "mission complete")
                or self.task.done()
            ),
            timeout_s,
        )
        assert not self.task.done(), f"the daemon ended early: {self.task.result()}"

    async def settle(self, sim_s: float) -> None:
        """Let the rover run on for ``sim_s`` simulated seconds."""
        until = self.rover.clock.now() + sim_s
        await wait_for(lambda: self.rover.clock.now() > until, 10.0)


@contextlib.asynccontextmanager
async def can_sitl(
    tmp_path: Path, mission: list[tuple[float, float]], faults: tuple[Fault, ...] = ()
) -> AsyncIterator[CanSitl]:
    channel = channel_name()
    overrides: dict[str, object] = {
        "link.url": f"can:virtual:{channel}",
        "link.gcs_url": None,
        "loop.speedup": SPEEDUP,
        "storage.state_dir": str(tmp_path / "state"),
        **SMALL_MISSION_EDITS,
    }
    config = load_config(None, overrides)
    plant = make_plant(faults)
    truth: list[StepRecord] = []
    plant.add_listener(truth.append)
    rover_bus = open_can_bus("virtual", channel)
    sim_clock = ScaledClock(SPEEDUP)
    rover = CanRover(plant, rover_bus, pose_rate_hz=50.0, cmd_timeout_s=0.5, clock=sim_clock)
    daemon = Daemon(config, ScaledClock(SPEEDUP))
    stop = asyncio.Event()
    rover_task = asyncio.create_task(rover.run())
    daemon_task = asyncio.create_task(daemon.run(stop))
    try:
        # A CAN rover has no mode to select: a mission command engages it (as an upload
        # over the GCS link would deliver it).
        await wait_for(lambda: daemon.ready.is_set() or daemon_task.done(), 30.0)
        daemon._on_mission(_local_mission(mission))
        yield CanSitl(daemon, rover, truth, stop, daemon_task)
    finally:
        stop.set()
        if not daemon_task.done():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(asyncio.shield(daemon_task), 5.0)
        daemon_task.cancel()
        rover_task.cancel()
        for task in (daemon_task, rover_task):
            with contextlib.suppress(asyncio.CancelledError):
                await task
        rover_bus.shutdown()


def _assert_mission_flown(sitl: CanSitl, mission: list[tuple[float, float]]) -> None:
    truth = sitl.truth
    for wx, wy in mission:
        closest = min(math.hypot(r.state.x - wx, r.state.y - wy) for r in truth)
        print(f"waypoint ({wx}, {wy}): closest approach {closest:.3f} m")
        assert closest < WAYPOINT_TOLERANCE_M, f"passed ({wx}, {wy}) at {closest:.2f} m"
    limits = sitl.daemon.config.limits
    for r in truth:  # what the rover applied is what it received over CAN
        assert math.isfinite(r.command.v)
        assert math.isfinite(r.command.w)
        assert abs(r.command.v) <= limits.max_speed_mps + 0.0005  # + half a DBC LSB
        assert abs(r.command.w) <= limits.max_yaw_rate_rad_s + 0.0005
    end = truth[-1].state
    assert math.hypot(end.x - mission[-1][0], end.y - mission[-1][1]) < 0.3
    assert abs(end.v) < 0.01


async def test_a_four_waypoint_mission_is_driven_to_the_end_over_can(
    tmp_path: Path, no_leaked_threads: None
) -> None:
    async with can_sitl(tmp_path, MISSION) as sitl:
        await sitl.wait_state(State.TRACKING, 20.0)
        await sitl.wait_mission_complete(90.0)
        sitl.stop.set()
        assert await asyncio.wait_for(sitl.task, 5.0) == 0
        await sitl.settle(1.0)
    _assert_mission_flown(sitl, MISSION)
    moving = [r for r in sitl.truth if r.command.v != 0.0]
    assert len(moving) > 200 * 10, "the rover drove for less than 10 s"  # 200 Hz physics
    assert sitl.rover.counters.commands_rejected == 0
    assert sitl.daemon.transport.counters.poses_rejected == 0


async def test_a_mission_survives_a_burst_of_corrupt_frames_and_every_one_is_counted(
    tmp_path: Path, no_leaked_threads: None
) -> None:
    burst = Fault("corrupt_frames", at_s=4.0, duration_s=2.0, probability=0.3)
    async with can_sitl(tmp_path, MISSION, faults=(burst,)) as sitl:
        await sitl.wait_mission_complete(90.0)
        await sitl.settle(1.0)
    _assert_mission_flown(sitl, MISSION)
    corrupted = sitl.rover.counters.frames_corrupted
    counters = sitl.daemon.transport.counters
    assert corrupted >= 10  # ~0.3 x 2 frames x 50 Hz x 2 s = 60, fewer if ticks run late
    assert counters.extra["crc_errors"] == corrupted
    # each corrupt half also leaves its partner unpaired: rejected, never half-used
    assert counters.poses_rejected == corrupted + counters.extra.get("unpaired_halves", 0)


async def test_the_rover_stops_on_its_own_when_the_daemon_dies_mid_mission(
    tmp_path: Path, no_leaked_threads: None
) -> None:
    async with can_sitl(tmp_path, [(30.0, 0.0)]) as sitl:
        await wait_for(lambda: sitl.rover.plant.state.v > 0.5, 30.0)
        sitl.task.cancel()  # a crash: no zero setpoints on the way out
        with contextlib.suppress(asyncio.CancelledError):
            await sitl.task
        died_s = sitl.rover.clock.now()
        await sitl.settle(3.0)
    timeout_s, period_s = sitl.rover.cmd_timeout_s, 1.0 / sitl.rover.pose_rate_hz
    assert sitl.rover.counters.command_timeouts == 1
    after = [r for r in sitl.truth if r.t_s > died_s + timeout_s + period_s + 0.01]
    assert after, "the rover did not run on after the daemon died"
    assert all(r.command == Command(0.0, 0.0) for r in after)
    assert abs(sitl.truth[-1].state.v) < 0.01  # it coasted to a stop


_CUSTOM_DBC = """VERSION ""
NS_ :
BS_:
BU_: ODO MCU PC
BO_ 512 ODOM_POS: 8 ODO
 SG_ chk : 0|8@1+ (1,0) [0|255] "" PC
 SG_ east_m : 8|20@1- (0.01,0) [-5242.88|5242.87] "m" PC
 SG_ north_m : 28|20@1- (0.01,0) [-5242.88|5242.87] "m" PC
 SG_ quality : 48|4@1+ (1,0) [0|15] "" PC
 SG_ seq : 52|4@1+ (1,0) [0|15] "" PC
BO_ 513 ODOM_YAW: 4 ODO
 SG_ chk : 0|8@1+ (1,0) [0|255] "" PC
 SG_ yaw : 8|16@1- (0.0001,0) [-3.2768|3.2767] "rad" PC
 SG_ seq : 24|4@1+ (1,0) [0|15] "" PC
BO_ 768 DRIVE: 6 PC
 SG_ chk : 0|8@1+ (1,0) [0|255] "" MCU
 SG_ speed : 8|16@1- (0.001,0) [-32.768|32.767] "m/s" MCU
 SG_ turn : 24|16@1- (0.001,0) [-32.768|32.767] "rad/s" MCU
 SG_ run : 40|1@1+ (1,0) [0|1] "" MCU
 SG_ seq : 44|4@1+ (1,0) [0|15] "" MCU
"""

_CUSTOM_NAMES = {
    "pose_xy_frame": "ODOM_POS", "pose_theta_frame": "ODOM_YAW", "command_frame": "DRIVE",
    "x_signal": "east_m", "y_signal": "north_m", "theta_signal": "yaw", "v_signal": "speed",
    "w_signal": "turn", "enable_signal": "run", "counter_signal": "seq", "crc_signal": "chk",
}  # fmt: skip


async def test_a_custom_dbc_with_other_names_ids_and_crc_position_works_end_to_end(
    tmp_path: Path, no_leaked_threads: None
) -> None:
    dbc = tmp_path / "custom.dbc"
    dbc.write_text(_CUSTOM_DBC)
    channel = channel_name()
    clock = FakeClock()
    rover_bus = open_can_bus("virtual", channel)
    plant = make_plant(start=Pose(-12.34, 56.78, -1.0))
    rover = CanRover(plant, rover_bus, dbc_path=dbc, clock=clock,
                     layout=CanLayout(**_CUSTOM_NAMES))  # fmt: skip
    transport = CanTransport(
        CanBusSettings("virtual", channel),
        layout=CanLayout(dbc_path=str(dbc), **_CUSTOM_NAMES),
        open_timeout_s=5.0,
    )
    notifier = can.Notifier(rover_bus, [rover.on_frame], timeout=0.05,
                            loop=asyncio.get_running_loop())  # fmt: skip
    opener = asyncio.create_task(transport.open())
    try:
        for _ in range(500):
            rover.tick(clock.now())
            await asyncio.sleep(0.01)
            if opener.done():
                break
        await opener
        clock.advance(0.02)
        rover.tick(clock.now())
        event = await asyncio.wait_for(transport.recv(), 5.0)
        while not isinstance(event, PoseSample):
            event = await asyncio.wait_for(transport.recv(), 5.0)
        assert event.pose.x == pytest.approx(-12.34, abs=0.005)
        assert event.pose.y == pytest.approx(56.78, abs=0.005)
        assert event.pose.theta == pytest.approx(-1.0, abs=0.0001)
        await transport.send(Command(0.25, -0.5))
        await wait_for(lambda: rover.counters.commands_accepted == 1)
        assert demand_now(plant, clock.now()) == Command(0.25, -0.5)
        assert transport.counters.poses_rejected == 0
        assert rover.counters.commands_rejected == 0
    finally:
        opener.cancel()
        await transport.close()
        notifier.stop(timeout=1.0)
        rover_bus.shutdown()
