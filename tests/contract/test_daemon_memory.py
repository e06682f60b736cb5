"""The whole daemon, in process, against a unicycle rover on the memory transport.

The fake vehicle implements our own interface (MemoryVehicle): it integrates the
commands the daemon sends with an ideal unicycle, sends its pose at 50 Hz and a
heartbeat at 2 Hz, on the daemon's clock.

Both run on one :class:`~tests.virtual_time.VirtualTimeLoop`: idle waits are skipped
and the loop's own CPU time counts ``CPU_SCALE`` times over, so a tick that computes
too long is still late, but a busy machine delaying this process in real time is not
seen at all (on the 8x real clock these tests saw stale poses that no rover would:
`make test` failed under load). Paths are built in the daemon's worker process, during
which loop time runs ahead; waits are bounded in loop seconds and in real seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.config import Config, load_config
from neurotrack.service.control.safety import State
from neurotrack.service.control.tick import ControlLoop
from neurotrack.service.daemon import Daemon, build_control
from neurotrack.service.errors import InitializationError
from neurotrack.service.mission.model import Mission, build_mission
from neurotrack.service.mission.protocol import MissionItem
from neurotrack.service.mission.store import MissionStore
from neurotrack.service.transports.memory import MemoryVehicle
from neurotrack.service.worker import PathWorker

from neurotrack.geometry import Command, Pose
from neurotrack.waypoints import WaypointPath
from tests.virtual_time import LoopClock, run_virtual, wait_until

CPU_SCALE = 4.0  # loop seconds per CPU second: the tick's work counts four times over
POSE_PERIOD_S = 0.02
_names = itertools.count()


@dataclass
class FakeRover:
    """An ideal unicycle driven by the daemon's last command."""

    vehicle: MemoryVehicle
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    guided: bool = False  # the operator selects GUIDED once the daemon is up (running())
    armed: bool = True
    statuses: int = 0
    send_poses: bool = True
    send_heartbeats: bool = True
    pose_offset: tuple[float, float] = (0.0, 0.0)
    trace: list[tuple[float, float, float, float]] = field(default_factory=list)

    async def run(self, clock: LoopClock, stop: asyncio.Event) -> None:
        t = clock.now()
        next_status = t
        for _ in range(1_000_000):
            if stop.is_set():
                return
            await clock.sleep_until(t + POSE_PERIOD_S)
            now = clock.now()
            cmd = self.vehicle.last_command if (self.guided and self.armed) else None
            v, w = (cmd.v, cmd.w) if cmd is not None else (0.0, 0.0)
            dt = now - t
            self.x += v * math.cos(self.theta) * dt
            self.y += v * math.sin(self.theta) * dt
            self.theta = math.remainder(self.theta + w * dt, 2 * math.pi)
            t = now
            self.trace.append((now, self.x, self.y, v))
            if self.send_poses:
                dx, dy = self.pose_offset
                self.vehicle.send_pose(Pose(self.x + dx, self.y + dy, self.theta))
            if now >= next_status and self.send_heartbeats:
                self.vehicle.send_status(guided=self.guided, armed=self.armed,
                                         custom_mode=15 if self.guided else 0)
                self.statuses += 1
                next_status = now + 0.5


def _config(tmp_path: Path, name: str, **overrides: object) -> Config:
    base: dict[str, object] = {
        "link.url": f"memory:{name}", "link.gcs_url": None,
        "storage.state_dir": str(tmp_path / "state"),
        "mission.on_start": "restart",  # the stored mission is driven once engaged
    }
    base.update(overrides)
    return load_config(None, base)


def _mission(points_enu: list[tuple[float, float]]) -> Mission:
    """A local-frame mission (MAV_FRAME_LOCAL_NED items: x north, y east)."""
    items = [MissionItem(seq=i, frame=1, command=16, x=north, y=east)
             for i, (east, north) in enumerate(points_enu)]
    return build_mission(items, None, 1e4)


def _store_mission(config: Config, points: list[tuple[float, float]]) -> None:
    MissionStore(config.storage.mission_path).save(_mission(points))


@dataclass
class Harness:
    daemon: Daemon
    rover: FakeRover
    clock: LoopClock
    stop: asyncio.Event
    task: asyncio.Task[int]

    async def wait_for(self, predicate: Callable[[], bool], timeout_s: float | None) -> None:
        """Wait until ``predicate()``: at most ``timeout_s`` loop seconds (None: no loop
        bound, while a path is built), and never more than a minute of real time."""
        def done() -> bool:
            if self.task.done():
                raise AssertionError(f"daemon ended early: {self.task.result()}")
            return predicate()

        await wait_until(done, timeout_s, "the condition")


@contextlib.asynccontextmanager
async def running(config: Config, name: str, *, operator_engages: bool = True,
                  left_engaged: bool = False, start: Pose | None = None,
                  path_worker: PathWorker | None = None) -> AsyncIterator[Harness]:
    """The daemon and the fake rover running on the loop's clock; stopped on the way out.

    Args:
        config: the daemon's.
        name: the memory channel.
        operator_engages: select GUIDED once the daemon has seen the vehicle (in MANUAL).
        left_engaged: the vehicle is GUIDED and armed before the daemon starts (a
            daemon restarted mid-mission).
        start: the rover's pose (default the origin, facing east).
        path_worker: the daemon's (default: its own worker process).
    """
    clock = LoopClock()
    rover = FakeRover(MemoryVehicle(name, clock), guided=left_engaged)
    if start is not None:
        rover.x, rover.y, rover.theta = start.x, start.y, start.theta
    daemon = Daemon(config, clock, path_worker=path_worker)
    stop, rover_stop = asyncio.Event(), asyncio.Event()
    rover_task = asyncio.create_task(rover.run(clock, rover_stop))
    task = asyncio.create_task(daemon.run(stop))
    try:
        # The operator engages as the engage rules want it: GUIDED selected once the
        # daemon is up and has seen the vehicle in another mode.
        await wait_until(lambda: task.done() or (
            daemon.ready.is_set() and daemon.control.state is not State.WAITING),
            10.0, "the daemon sees the vehicle")
        if operator_engages:
            rover.guided = True
        yield Harness(daemon, rover, clock, stop, task)
    finally:
        stop.set()
        rover_stop.set()
        await asyncio.wait_for(task, 5.0)
        await asyncio.wait_for(rover_task, 5.0)


def _run(main: Callable[[], Coroutine[Any, Any, None]], cpu_scale: float = CPU_SCALE) -> None:
    run_virtual(main, cpu_scale=cpu_scale)


HarnessTest = Callable[[Harness], Coroutine[Any, Any, None]]
Run = Callable[[HarnessTest], None]


@pytest.fixture
def harness(tmp_path: Path, request: pytest.FixtureRequest) -> Run:
    """harness(test): runs ``await test(h)`` against a daemon with the stored mission
    (the default three-leg one, or the points given by indirect parametrisation)."""
    name = f"test-{next(_names)}"
    points = getattr(request, "param", [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)])
    config = _config(tmp_path, name)
    if points:
        _store_mission(config, points)

    def run(test: HarnessTest) -> None:
        async def main() -> None:
            async with running(config, name) as h:
                await test(h)

        _run(main)

    return run


def _limits_hold(daemon: Daemon, rover: FakeRover) -> None:
    lim = daemon.config.limits
    cmds = rover.vehicle.commands
    assert cmds, "no commands were sent"
    for _, cmd in cmds:
        assert math.isfinite(cmd.v)
        assert math.isfinite(cmd.w)
        assert abs(cmd.v) <= lim.max_speed_mps + 1e-9
        assert abs(cmd.w) <= lim.max_yaw_rate_rad_s + 1e-9


def _no_jumps(daemon: Daemon, stamped: list[tuple[float, Command]]) -> None:
    """Between consecutive commands, v and w change no faster than the limits allow.

    The guard limits the change per tick to accel * (ticks elapsed * period). The
    stamps are taken at send time: tick start (jitter < one period) plus the tick's
    compute time, which the loop's CPU_SCALE magnifies; hence two periods of slack.
    """
    lim, period = daemon.config.limits, 1.0 / daemon.config.loop.rate_hz
    for (ta, a), (tb, b) in itertools.pairwise(stamped):
        slack_s = tb - ta + 2 * period
        assert abs(b.v - a.v) <= lim.max_accel_mps2 * slack_s + 1e-9, (ta, a, tb, b)
        assert abs(b.w - a.w) <= lim.max_yaw_accel_rad_s2 * slack_s + 1e-9, (ta, a, tb, b)


def test_stored_mission_is_driven_to_the_end_and_the_rover_holds_there(harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(lambda: h.daemon.state is State.TRACKING, 10.0)
        await h.wait_for(lambda: h.daemon.state is State.HOLDING, 40.0)
        assert h.daemon.control.reason == "mission complete"
        assert math.hypot(h.rover.x - 0.0, h.rover.y - 3.0) < 0.3
        for wx, wy in [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]:
            closest = min(math.hypot(x - wx, y - wy) for _, x, y, _ in h.rover.trace)
            assert closest < 0.5, f"passed waypoint ({wx}, {wy}) at {closest:.2f} m"
        _limits_hold(h.daemon, h.rover)
        first_moving = next(c for _, c in h.rover.vehicle.commands if c.v != 0.0)
        assert abs(first_moving.v) < 0.05, "the first command must start from rest"

    harness(test)


def test_stale_pose_brings_the_rover_to_a_stop_and_it_resumes_from_rest(harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(lambda: h.daemon.state is State.TRACKING, 10.0)
        await h.wait_for(lambda: h.rover.vehicle.last_command is not None
                         and h.rover.vehicle.last_command.v > 0.3, 10.0)
        h.rover.send_poses = False
        lost_at = h.clock.now()
        await h.wait_for(lambda: h.daemon.state is State.HOLDING, 10.0)
        stopped = [t for t, c in h.rover.vehicle.commands if t > lost_at and c.v == 0.0]
        lim = h.daemon.config.limits
        assert stopped[0] - lost_at <= (h.daemon.config.safety.pose_timeout_s
                                        + lim.max_speed_mps / lim.max_accel_mps2 + 0.2)
        resumed_at = h.clock.now()
        h.rover.send_poses = True
        await h.wait_for(lambda: h.daemon.state is State.TRACKING, 10.0)
        await h.wait_for(lambda: h.clock.now() > resumed_at + 1.0, 10.0)
        after = [(t, c) for t, c in h.rover.vehicle.commands if t > resumed_at]
        first_moving = next(c for _, c in after if c.v != 0.0)
        assert first_moving.v < 0.05, "resume must start from rest"
        _no_jumps(h.daemon, after)

    harness(test)


def test_leaving_guided_stops_commanding_motion_at_once_and_goes_idle(harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(lambda: h.rover.vehicle.last_command is not None
                         and h.rover.vehicle.last_command.v > 0.3, 15.0)
        h.rover.guided = False
        await h.wait_for(lambda: h.daemon.state is State.IDLE, 5.0)
        left_at = h.clock.now()
        await h.wait_for(lambda: h.clock.now() > left_at + 0.5, 5.0)
        later = [c for t, c in h.rover.vehicle.commands if t > left_at]
        assert later
        assert all(c.v == 0.0 and c.w == 0.0 for c in later)
        assert h.daemon.control.reason == "vehicle in MANUAL, not GUIDED"
        assert h.rover.vehicle.channel.engage_requests == 0, "never re-engages without auto_engage"

    harness(test)


HOME = MissionItem(seq=0, frame=0, command=16, x=47.0, y=8.0)  # an ArduPilot home item


@pytest.mark.parametrize("harness", [[]], indirect=True)
def test_telemetry_counts_items_as_ground_stations_do_and_forgets_a_lost_vehicle(
        harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(h.daemon.ready.is_set, 10.0)
        items = [HOME, *(MissionItem(seq=i, frame=1, command=16, x=north, y=east)
                         for i, (east, north) in enumerate([(6.0, 0.0), (6.0, 6.0)], start=1))]
        h.daemon._on_mission(build_mission(items, None, 1e4))
        await h.wait_for(lambda: h.rover.vehicle.last_command is not None
                         and h.rover.vehicle.last_command.v > 0.3, 15.0)
        assert h.daemon.last_record is not None
        snap = h.daemon.snapshot(h.daemon.last_record)
        assert snap.waypoint_index == 1, "the first waypoint after home is item 1"
        assert (snap.mode, snap.armed) == (15, True)
        assert snap.x_m == pytest.approx(h.rover.x, abs=0.2)
        assert snap.y_m == pytest.approx(h.rover.y, abs=0.2)
        assert snap.command_speed_mps is not None
        assert snap.command_speed_mps > 0.3
        h.rover.send_heartbeats = False
        await h.wait_for(lambda: h.daemon.state is State.WAITING, 10.0)
        snap = h.daemon.snapshot(h.daemon.last_record)
        assert (snap.waypoint_index, snap.progress, snap.x_m, snap.mode) == (
            None, None, None, None)
        assert snap.vehicle_age_s is not None
        assert snap.vehicle_age_s > h.daemon.config.safety.vehicle_timeout_s

    harness(test)


def test_pose_jump_is_rejected_counted_and_stops_the_rover(harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(lambda: h.rover.vehicle.last_command is not None
                         and h.rover.vehicle.last_command.v > 0.3, 15.0)
        h.rover.pose_offset = (5.0, 0.0)
        await h.wait_for(lambda: h.daemon.state is State.HOLDING, 10.0)
        assert h.daemon.rejected_poses > 0
        assert "jumped" in (h.daemon.control.reason or "")

    harness(test)


def test_stop_event_streams_zero_setpoints_and_returns_zero_quickly(harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(lambda: h.rover.vehicle.last_command is not None
                         and h.rover.vehicle.last_command.v > 0.3, 15.0)
        loop = asyncio.get_running_loop()
        began = loop.time()
        h.stop.set()
        status = await asyncio.wait_for(h.task, 2.0)
        assert status == 0
        assert loop.time() - began < 1.0
        tail = h.rover.vehicle.commands[-3:]
        assert all(c.v == 0.0 and c.w == 0.0 for _, c in tail)

    harness(test)


@pytest.mark.parametrize("harness", [[]], indirect=True)
def test_new_mission_while_tracking_takes_over_without_a_jump(harness: Run) -> None:
    async def test(h: Harness) -> None:
        await h.wait_for(h.daemon.ready.is_set, 10.0)
        assert h.daemon.state in (State.IDLE, State.WAITING)  # no mission: not tracking
        first = _mission([(6.0, 0.0)])
        h.daemon._on_mission(first)
        await h.wait_for(lambda: h.rover.vehicle.last_command is not None
                         and h.rover.vehicle.last_command.v > 0.5, 15.0)
        switch_at = h.clock.now()
        second = _mission([(h.rover.x + 2.0, 2.0), (h.rover.x + 2.0, 5.0)])
        h.daemon._on_mission(second)
        await h.wait_for(lambda: h.clock.now() > switch_at + 1.0, 5.0)
        around = [(t, c) for t, c in h.rover.vehicle.commands
                  if switch_at - 0.5 < t < switch_at + 1]
        _no_jumps(h.daemon, around)
        assert min(c.v for _, c in around) > 0.2, "the takeover must not stop the rover"
        assert h.daemon.state is State.TRACKING

    harness(test)


def test_a_corrupt_mission_store_stops_start_up_naming_the_file(tmp_path: Path) -> None:
    config = _config(tmp_path, f"test-{next(_names)}")
    config.storage.mission_path.parent.mkdir(parents=True)
    config.storage.mission_path.write_text("{not json")
    daemon = Daemon(config, LoopClock())

    async def main() -> None:
        with pytest.raises(InitializationError, match=r"mission\.json"):
            await daemon.run(asyncio.Event())

    _run(main)
    assert not daemon.transport.is_open, "the link must not be opened with a bad store"


@pytest.mark.parametrize("kind", ["backstepping", "pure_pursuit"])
def test_the_configured_controller_drives_the_mission(tmp_path: Path, kind: str) -> None:
    name = f"test-{next(_names)}"
    config = _config(tmp_path, name, **{"controller.type": kind})
    _store_mission(config, [(3.0, 0.0), (3.0, 2.0)])

    async def main() -> None:
        async with running(config, name) as h:
            assert isinstance(h.daemon.control, ControlLoop)
            assert h.daemon.control.tracker.name == kind
            await h.wait_for(lambda: h.daemon.state is State.HOLDING, 30.0)
            assert h.daemon.control.reason == "mission complete"
            assert math.hypot(h.rover.x - 3.0, h.rover.y - 2.0) < 0.3
            _limits_hold(h.daemon, h.rover)

    _run(main)


def test_a_long_mission_starts_without_a_stale_pose_stop(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    # Building this path costs far more than the pose timeout in loop time (checked
    # below: its CPU time, scaled as the loop scales it); built inside a tick, it made
    # the next tick see a stale pose and stop. 10x, not CPU_SCALE: the build takes
    # ~0.15 s of CPU here, and a machine several times faster must still need a
    # worker thread to pass (a tick's own work, ~0.5 ms, still costs < 1/4 period).
    cpu_scale = 10.0
    points = [(2.0 + 2.0 * i, 0.8 * (i % 2)) for i in range(2000)]
    name = f"test-{next(_names)}"
    config = _config(tmp_path, name)
    _store_mission(config, points)
    began = time.thread_time()
    WaypointPath.build([(0.0, 0.0), *points], build_control(config).reference.path_limits)
    build_clock_s = (time.thread_time() - began) * cpu_scale
    assert build_clock_s > config.safety.pose_timeout_s, "the test needs a slower build"
    caplog.set_level(logging.INFO, logger="neurotrack.daemon")

    async def main() -> None:
        async with running(config, name) as h:
            # No loop-time bound: while the worker thread builds, loop time runs ahead.
            await h.wait_for(lambda: h.rover.x > 2.0, None)  # started, and 2 m down the path
            assert h.daemon.state is State.TRACKING
            states = [r.getMessage() for r in caplog.records if "event=state" in r.getMessage()]
            assert states, "no state changes were logged"
            assert not [s for s in states if "new=stopping" in s], states
            assert isinstance(h.daemon.control, ControlLoop)
            assert h.daemon.control.reference.path_builds == 1
            # Setpoints kept streaming while the path was built.
            stamps = [t for t, _ in h.rover.vehicle.commands]
            assert max(b - a for a, b in itertools.pairwise(stamps)) < 0.5 * build_clock_s
            assert max(b - a for a, b in itertools.pairwise(stamps)) < config.safety.pose_timeout_s

    _run(main, cpu_scale)
