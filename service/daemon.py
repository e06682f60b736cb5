"""The daemon: composes the links, transport, mission server, telemetry, loop and safety.

::

    config ──> Daemon.run(stop)
                 ├─ transport (registry: mavlink | can | memory) ── open: link up, the
                 │                                     vehicle not awaited (WAITING until heard)
                 ├─ GCS MavlinkLink (optional)         mission server + telemetry on
                 │                                     both MAVLink links, from the start
                 ├─ READY=1 (systemd)
                 └─ TaskGroup
                      ├─ receive pump:  transport events -> ControlLoop.on_pose / on_vehicle
                      ├─ control loop:  fixed rate; ControlLoop.tick -> transport.send
                      │                 -> run log, telemetry, WATCHDOG=1, STATUS=
                      ├─ mission poll:  MissionServer.poll at MISSION_POLL_HZ (20 Hz)
                      └─ engage:        only with link.auto_engage (start-up, reboot, upload)
               stop set (SIGTERM/SIGINT): zero setpoints streamed, links closed, return 0

All state lives on one event loop; the control tick itself is synchronous
(:class:`~neurotrack.service.control.tick.ControlLoop`), so a mission arriving between
ticks can never be seen half-applied. The daemon holds the loop only through its
:class:`~neurotrack.service.control.tick.ControlSurface` and reports what each tick
returns (:class:`~neurotrack.service.control.tick.TickRecord`); the steps of a tick
are in docs/ARCHITECTURE.md, "One tick".
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import time
from collections.abc import Callable, Generator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from neurotrack.geometry import STOP
from neurotrack.link.ardupilot import INITIALISING
from neurotrack.link.clock import Clock
from neurotrack.path_transfer import PathTables
from neurotrack.waypoints import WaypointPath

from .config import Config
from .control.compose import path_limits_of, rover_limits_of, safety_params_of, tracker_of
from .control.engagement import Engagement, MissionOrigin, OnStart
from .control.limits import CommandLimiter
from .control.pose_rate import HoldRule
from .control.reference import MissionReference, PathRequest
from .control.safety import PoseGate, SafetyMonitor, Severity, State, StopReason
from .control.scheduler import LoopStats, TickTiming, run_fixed_rate
from .control.tick import ControlLoop, ControlSurface, TickRecord
from .errors import InitializationError
from .live_params import LiveParameters
from .logs import RateLimitedLog
from .mavlink.ftp import FtpRefuser
from .mavlink.link import MavlinkLink, MavMessage
from .mavlink.params import ParamServer
from .mavlink.progress import MissionProgress, MissionView
from .mavlink.replay import ReplayWindow, window_for, write_snapshot
from .mavlink.telemetry import StatusSnapshot, Telemetry
from .mavlink.transport import MavlinkTransport
from .mission.follower import NOT_YET, AutopilotMission, Followed
from .mission.model import Mission
from .mission.pathcheck import PathCheck, PathProblem
from .mission.progress import Progress, ProgressStore, mission_fingerprint
from .mission.server import MissionServer
from .mission.store import MissionStore, MissionStoreError
from .notify import Notifier
from .runlog import MiB, RunLog
from .statefiles import LatestWriter
from .transports.base import (
    GlobalOrigin,
    LinkNotice,
    PoseSample,
    Transport,
    TransportError,
    VehicleStatus,
    VehicleSteering,
)
from .transports.registry import make_transport
from .worker import PathWorker

_log = logging.getLogger("neurotrack.daemon")

MISSION_POLL_HZ = 20.0
#: How often the signing replay window is saved when it changed [s]. The MAVLink
#: signing spec asks for at least once a minute and at shutdown.
SIGNING_SAVE_PERIOD_S = 10.0
GCS_SYSTEM_ID = 255
STATUS_PERIOD_S = 1.0  # real seconds between STATUS= updates
SHUTDOWN_STOP_SETPOINTS = 5  # zero setpoints sent on the way out
SHUTDOWN_STOP_PERIOD_S = 0.02  # real seconds between them
CLOSE_TIMEOUT_S = 0.3  # real seconds allowed for closing links on the way out
ENGAGE_TIMEOUT_S = 60.0  # real seconds one engage attempt may take
REBOOT_GAP_S = 1.5  # clock seconds without a heartbeat (10 Hz asked, 1 Hz after a reboot)
#                     that can mean a reboot
#: Uploads, clears and set-current to 1/191 while the daemon follows the autopilot.
FOLLOWING = ("mission.source is autopilot: the daemon drives the autopilot's own mission; "
             "upload to the autopilot (1/1) and set its current item there")
#: Real seconds of a tick spent turning a built path's arrays into its per-tick tables
#: (``WaypointPath.assemble``, chunks under 1 ms): a 138 000-sample path took 54-129 ms,
#: spread over the ticks so none is late (docs/RELIABILITY.md, "Path budget").
PATH_LOAD_SLICE_S = 0.003
MISSION_CLOCK = time.monotonic  # the mission server's time: real seconds (see below)
# A state change is logged at the level its STATUSTEXT severity means.
SEVERITY_LEVEL = {Severity.ERROR: logging.ERROR, Severity.WARNING: logging.WARNING,
                  Severity.NOTICE: logging.INFO, Severity.INFO: logging.INFO}


def awaited_text(config: Config) -> str:
    """What the daemon waits for before anything else, in words (the WAITING reason)."""
    url = config.link_url
    if url.kind == "mavlink":
        return (f"a HEARTBEAT from autopilot {config.link.autopilot_system}/"
                f"{config.link.autopilot_component} on {config.link.url}")
    if url.kind == "can":
        return f"pose frames on {config.link.url}"
    return f"vehicle status on {config.link.url}"


def build_control(config: Config, defer_builds: bool = False) -> ControlLoop:
    """The control tick's steps from the config, composed into one loop.

    ``defer_builds``: waypoint paths are built off the tick (the daemon does).
    """
    path, safety = config.path, config.safety
    params = safety_params_of(config)
    # Hold (do not chase) once a pose is older than ~3 ticks or ~2.5 pose periods,
    # whichever is longer, and always well before it is stale (control/pose_rate.py):
    # from the requested rate until the loop has measured the one that arrives.
    hold = HoldRule(1.0 / config.loop.rate_hz, safety.pose_timeout_s)
    engagement = Engagement(OnStart(config.mission.on_start), config.link.auto_engage,
                            has_modes=config.link_url.kind != "can")
    return ControlLoop(
        poses=PoseGate(params), safety=SafetyMonitor(params, awaited_text(config), engagement),
        reference=MissionReference(path_limits_of(config), path.max_lead_m,
                                   defer_builds=defer_builds,
                                   reverse_start=path.reverse_start),
        tracker=tracker_of(config), limiter=CommandLimiter(rover_limits_of(config)),
        hold_after_s=hold.hold_after_s(1.0 / config.link.stream_rate_hz), hold_rule=hold,
        steering=None if config.limits.steering == "auto" else config.limits.steering,
        speed_lag_s=config.limits.speed_lag_s)


def _undrivable(exc: BaseException) -> ValueError:
    """A path build's exception as the undrivable-path error the control loop reports.

    A ValueError is an undrivable mission; anything else (out of memory, the worker
    killed: BrokenProcessPool, a bug) is logged and reported the same way: the
    mission is kept and not driven, the daemon goes on streaming zeros.
    """
    if isinstance(exc, ValueError):
        return exc
    _log.error("event=path_build_failed error=%r", exc, exc_info=exc)
    return ValueError(f"path build failed: {type(exc).__name__}: {exc}"[:200])


class _LiveCheck:
    """The upload check with the path settings in force when it runs (they are live
    parameters). Pickled, for the worker process, as the :class:`PathCheck` of the
    configuration in force then.

    Args:
        config: the configuration in force.
    """

    def __init__(self, config: Callable[[], Config]) -> None:
        self._config = config

    def current(self) -> PathCheck:
        """The check with the settings in force now."""
        config = self._config()
        return PathCheck(path_limits_of(config), config.limits.max_speed_mps)

    def __call__(self, mission: Mission) -> PathProblem | None:
        return self.current()(mission)

    def __reduce__(self) -> tuple[type[PathCheck], tuple[Any, ...]]:
        check = self.current()
        return PathCheck, (check.limits, check.max_speed_mps)


def _from_ground_station(msg: MavMessage) -> bool:
    """A ground station's message (sysid 255, the QGC/MAVProxy/Mission Planner default):
    its address is pinned in the GCS link's reply table. With signing, every signed
    sender is trusted instead (``MavlinkLink``)."""
    return bool(msg.get_srcSystem() == GCS_SYSTEM_ID)


class Daemon:
    """The companion daemon (see the module docstring).

    Args:
        config: the validated configuration.
        clock: the daemon clock (a ScaledClock, accelerated in SITL).
        transport: use this transport instead of building one from ``link.url``.
        notifier: systemd notifier (default: from the environment).
        path_worker: where upload checks and path builds run (default: a worker
            process, see :mod:`.worker`); the daemon shuts it down.
    """

    def __init__(self, config: Config, clock: Clock, *, transport: Transport | None = None,
                 notifier: Notifier | None = None,
                 path_worker: PathWorker | None = None) -> None:
        # Parameters set from a ground station and saved are laid over the file's values.
        self.live = LiveParameters(config, notify=self._notify)
        self.config = config = self.live.config
        self.clock = clock
        self.control: ControlSurface = build_control(config, defer_builds=True)
        self.live.attach(self.control)
        self.params: ParamServer | None = None
        self.follower: AutopilotMission | None = None  # mission.source: autopilot
        self.ftp = FtpRefuser(config.link.system_id, config.link.component_id)
        self.stats = LoopStats()
        self.notifier = notifier or Notifier()
        self.transport = transport or make_transport(config, clock)
        self.links: list[MavlinkLink] = []  # the autopilot's (MAVLink transports), the GCS's
        self.missions: MissionServer | None = None
        self.telemetry: Telemetry | None = None
        self.progress: MissionProgress | None = None  # MISSION_CURRENT, MISSION_ITEM_REACHED
        self._mission_view = MissionView()
        self.runlog: RunLog | None = None
        self.origin: GlobalOrigin | None = None
        self.last_record: TickRecord | None = None
        self.ready = asyncio.Event()
        self.send_errors = 0
        self._limited = RateLimitedLog(_log)
        self._engage_wanted = asyncio.Event()
        self._last_vehicle_s: float | None = None
        self._reboots_seen = 0
        self._last_status_real_s = -math.inf
        self._pose_rate_logged: float | None = None  # the measured pose rate last logged [Hz]
        self._build: tuple[PathRequest, asyncio.Future[PathTables]] | None = None
        # A built path being turned into its per-tick tables, a slice a tick.
        self._loading: tuple[PathRequest, Generator[None, None, WaypointPath]] | None = None
        self._mission_seqs: tuple[int, ...] = ()  # item seq of each waypoint the loop drives
        self._vehicle: VehicleStatus | None = None  # the last vehicle status, for telemetry
        self._speed_mps: float | None = None  # ground speed of the last accepted pose
        # Uploaded missions are checked (can their path be built within budget?) and
        # paths built in a worker process: ~90 ms and ~200 ms for 2000 items would
        # cost ticks on the loop, and did in a worker thread (the GIL; .worker).
        self._worker = path_worker or PathWorker()
        self._path_check = _LiveCheck(lambda: self.live.config)
        self._link_problem: str | None = None
        self._files = ThreadPoolExecutor(max_workers=1, thread_name_prefix="state-files")
        # Mission store writes (fsync) off the loop, on their own thread: a run log being
        # compressed on the other must not delay a mission's ACK.
        self._mission_writes = ThreadPoolExecutor(max_workers=1,
                                                  thread_name_prefix="mission-store")
        self.progress_store = ProgressStore(config.storage.state_dir / "progress.json")
        self._progress_writer = LatestWriter(self.progress_store.save, self._files)
        self._fingerprint = mission_fingerprint(())
        self._mission_len = 0
        self._progress_wp: int | None = None

    # ----------------------------------------------------------------- setup

    def _make_mission_server(self) -> MissionServer:
        # Real monotonic time, not the daemon clock: the mission protocol's peer (our
        # upload CLI, MAVProxy, a GCS) runs in real time even in accelerated SITL, so
        # the 250 ms item timeout and the give-up must not shrink by --speedup.
        following = self.config.mission.source == "autopilot"
        try:
            server = MissionServer(
                store=MissionStore(self.config.storage.mission_path), origin=lambda: self.origin,
                on_mission=self._on_mission, clock=MISSION_CLOCK,
                system_id=self.config.link.system_id,
                component_id=self.config.link.component_id,
                check=self._path_check, executor=self._worker,
                save_executor=self._mission_writes,
                refuse_changes=FOLLOWING if following else None)
        except MissionStoreError as exc:
            raise InitializationError(f"stored mission is unusable: {exc}") from exc
        if following:
            # Nothing yet, as found at start-up: not a mission command, which with
            # auto_engage would put an engagement in force before the operator's.
            self._autopilot_mission_awaited(NOT_YET)
        current = server.current
        if current is not None and not current.is_empty:
            self._reload(current)
        return server

    def _follow_autopilot(self, link: MavlinkLink) -> None:
        """``mission.source: autopilot``: download and follow the autopilot's mission."""
        ids = (self.config.link.system_id, self.config.link.component_id)
        autopilot = (self.config.link.autopilot_system, self.config.link.autopilot_component)
        follower = AutopilotMission(send=link.send, clock=MISSION_CLOCK,
                                    origin=lambda: self.origin, on_mission=self._on_followed,
                                    check=self._path_check, executor=self._worker,
                                    own_ids=ids, autopilot=autopilot,
                                    on_waiting=self._autopilot_mission_awaited)
        link.add_handler(lambda msg, _link: follower.handle(msg))
        self.follower = follower

    def _autopilot_mission_awaited(self, reason: str) -> None:
        """Nothing found on the autopilot yet, and why (the reason idle says)."""
        self.control.set_mission((), 0, origin=MissionOrigin.STORED, absent=reason)

    def _on_followed(self, followed: Followed) -> None:
        """The autopilot's mission changed (or could not be driven): as if uploaded, under
        the same engage and restart rules (the first one found is the stored one)."""
        mission = followed.mission
        if self.missions is not None:
            self.missions.show(mission)
        if followed.reason is not None:  # said at once, whatever the vehicle's mode
            bad = "not drivable" in followed.reason or "could not be read" in followed.reason
            self._notify(f"neurotrack: {followed.reason}"[:200],
                         int(Severity.WARNING if bad else Severity.INFO))
        else:
            self._notify(f"neurotrack: following the autopilot's mission: "
                         f"{len(mission.waypoints_enu)} waypoints from item "
                         f"{mission.start_seq}", int(Severity.INFO))
        if followed.first and not mission.is_empty:
            self._reload(mission)
        elif followed.first:
            self._load_mission(mission, MissionOrigin.STORED, absent=followed.reason)
        else:
            self._on_mission(mission, absent=followed.reason)

    def _notify(self, text: str, severity: int) -> None:
        if self.telemetry is not None:
            self.telemetry.send_text(text, severity)

    def _reload(self, mission: Mission) -> None:
        """The mission found at start-up, under ``mission.on_start`` (the restart rules)."""
        waypoints, on_start = mission.waypoints_enu, OnStart(self.config.mission.on_start)
        start, rejoin = mission.start_index, False
        if on_start is OnStart.RESTART:
            start = 0
        elif on_start is OnStart.RESUME:
            resumed = self.progress_store.resume_index(waypoints)
            start, rejoin = (start, False) if resumed is None else (resumed, True)
        self._load_mission(mission, MissionOrigin.STORED, start, rejoin)
        self._progress_wp = start
        source = ("the autopilot" if self.config.mission.source == "autopilot"
                  else self.config.storage.mission_path)
        _log.info("event=mission_reloaded waypoints=%d start_seq=%d start=%d on_start=%s "
                  "path=%s", len(waypoints), mission.start_seq, start, on_start.value, source)

    def _load_mission(self, mission: Mission, origin: MissionOrigin = MissionOrigin.COMMANDED,
                      start: int | None = None, rejoin: bool = False,
                      absent: str | None = None) -> bool:
        """Hand a mission to the loop and to the progress report (empty = cleared).

        Args:
            mission: the mission.
            origin: found at start-up, or commanded since (the restart rules).
            start: the waypoint to start from (default: the mission's current item).
            rejoin: rejoin the leg ending at ``start`` at its nearest point (a resume).
            absent: with nothing to drive, why (the state's reason).

        Returns:
            True if auto_engage should engage the vehicle now.
        """
        start = mission.start_index if start is None else start
        if mission.is_empty:
            want = self.control.set_mission((), 0, (), (), origin, absent=absent)
            self._mission_seqs = ()
            self._mission_view = MissionView()
        else:
            options = mission.waypoint_options
            want = self.control.set_mission(mission.waypoints_enu, start, options,
                                            mission.waypoint_seqs, origin, rejoin)
            self._mission_seqs = mission.waypoint_seqs
            self._mission_view = MissionView(len(mission.items), mission.waypoint_seqs,
                                             start, tuple(o.hold_s for o in options))
        if self.progress is not None:
            self.progress.set_mission(self._mission_view)
        waypoints = () if mission.is_empty else mission.waypoints_enu
        self._fingerprint, self._mission_len = mission_fingerprint(waypoints), len(waypoints)
        return want

    def _gcs_link(self) -> MavlinkLink:
        url = self.config.gcs_link_url
        assert url is not None
        return MavlinkLink(url.pymavlink, name="gcs", source_system=self.config.link.system_id,
                           source_component=self.config.link.component_id,
                           signing_key=self.config.signing_key, clock=self.clock.now,
                           trusted=_from_ground_station, speedup=self.clock.speedup)

    def _make_telemetry(self) -> Telemetry | None:
        if not self.links:
            return None  # no MAVLink link (CAN): nowhere to publish
        return Telemetry(self.links, rate_hz=self.config.link.telemetry_rate_hz)

    @property
    def replay_window(self) -> ReplayWindow | None:
        """The signing key's replay window, shared by both links (None without a key)."""
        key = self.config.signing_key
        return None if key is None else window_for(key)

    def _signing_path(self) -> Path:
        return self.config.storage.state_dir / "signing.json"

    async def _open(self) -> None:
        window = self.replay_window
        if window is not None and window.load(self._signing_path()):
            _log.info("event=signing_state_restored path=%s", self._signing_path())
        self._worker.start()  # in the background: its imports take ~0.3 s, no tick waits
        self.missions = self._make_mission_server()
        _log.info("event=opening link=%s", self.config.link.url)
        await self.transport.open(wait_for_peer=False)
        self._link_problem = self.transport.link_problem
        self.control.on_link(self._link_problem)
        _log.info("event=state new=waiting reason=%r", self.control.reason)
        if isinstance(self.transport, MavlinkTransport):
            self.links.append(self.transport.link)
            if self.config.mission.source == "autopilot":
                self._follow_autopilot(self.transport.link)
        if self.config.link.gcs_url is not None:
            gcs = self._gcs_link()
            await gcs.open()
            self.links.append(gcs)
        for each in self.links:
            each.add_handler(self._on_mavlink)
        self.telemetry = self._make_telemetry()
        if self.telemetry is not None:
            # Mission progress goes to ground stations on the GCS link only: on the
            # autopilot's link ArduPilot would forward it to every ground station next to
            # its own MISSION_CURRENT (another seq, from 1/1), and MAVProxy, which does
            # not tell components apart there, would announce both in turn.
            autopilot = (self.transport.link if isinstance(self.transport, MavlinkTransport)
                         else None)
            self.progress = MissionProgress([each for each in self.links if each is not autopilot],
                                            self.telemetry.send_text)
            self.progress.set_mission(self._mission_view)
            link = self.config.link
            self.params = ParamServer(self.live.table, value=self.live.value, set=self.live.set,
                                      links=self.links, send_text=self.telemetry.send_text,
                                      system_id=link.system_id, component_id=link.component_id)
        if self.config.storage.run_log:
            storage = self.config.storage
            self.runlog = RunLog(storage.runs_dir, max_bytes=round(storage.run_log_max_mb * MiB),
                                 keep_bytes=round(storage.run_logs_keep_mb * MiB),
                                 executor=self._files)
            _log.info("event=run_log path=%s", self.runlog.path)

    async def _close(self) -> None:
        with contextlib.suppress(Exception):
            async with asyncio.timeout(CLOSE_TIMEOUT_S):
                await self.live.flush()
        for each in reversed(self.links):
            with contextlib.suppress(Exception):
                async with asyncio.timeout(CLOSE_TIMEOUT_S):
                    await each.close()
        with contextlib.suppress(Exception):
            async with asyncio.timeout(CLOSE_TIMEOUT_S):
                await self.transport.close()
        if self.runlog is not None:
            self.runlog.close()
        self._save_signing()
        self._worker.shutdown(wait=False, cancel_futures=True)  # (a build is not waited for)
        self._mission_writes.shutdown(wait=True)  # a mission being stored is finished first
        self._files.shutdown(wait=True, cancel_futures=True)  # (a log compression queued
        # for later is dropped: the next start-up does it)
        self.notifier.close()

    # ----------------------------------------------------------------- running

    async def run(self, stop: asyncio.Event) -> int:
        """Run until ``stop`` is set; returns the exit status (0 after a clean stop).

        Raises:
            InitializationError: the mission store is unusable.
            TransportError: a link cannot be opened.
        """
        try:
            # Opening binds and starts links; it never waits for the vehicle (WAITING
            # says what is awaited), so READY=1 and the ground-station endpoint come
            # at once and a late autopilot never fails the service's start.
            await self._open()
            # What start-up made (modules, links, the stored mission) lives as long as
            # the daemon: kept out of the collector's full passes, which walk every
            # tracked object on the loop (61 ms, 2 missed ticks, during a 2000-item
            # upload without this; benchmarks/bench_path_budget.py).
            gc.freeze()
            self.notifier.ready(self._status_text())
            _log.info("event=ready rate_hz=%g controller=%s", self.config.loop.rate_hz,
                      self.config.controller.type)
            self.ready.set()  # (auto_engage never acts at start-up: the restart rules)
            await self._run_tasks(stop)
            return 0
        finally:
            if self._build is not None:  # a path still being built is not wanted any more
                self._build[1].cancel()
            self._loading = None
            if self.transport.is_open:  # whatever ended the run: command a stop first
                await self._stream_stop()
            self.notifier.stopping()
            await self._close()

    async def _run_tasks(self, stop: asyncio.Event) -> None:
        async with asyncio.TaskGroup() as group:
            tasks = [group.create_task(self._receive(stop)),
                     group.create_task(self._poll_missions(stop))]
            if self.replay_window is not None:
                tasks.append(group.create_task(self._persist_signing(stop)))
            if self.config.link.auto_engage:
                tasks.append(group.create_task(self._engage_loop(stop)))
            await run_fixed_rate(self.clock, self.config.loop.rate_hz, self._tick, stop,
                                 pose_stamp=self._pose_stamp)
            for task in tasks:
                task.cancel()

    def _pose_stamp(self) -> float | None:
        return self.control.pose_stamp_s

    async def _stream_stop(self) -> None:
        """Zero setpoints on the way out, so the rover halts now, not on its own timeout."""
        for i in range(SHUTDOWN_STOP_SETPOINTS):
            with contextlib.suppress(TransportError, OSError):
                await self.transport.send(STOP)
            if i + 1 < SHUTDOWN_STOP_SETPOINTS:
                await asyncio.sleep(SHUTDOWN_STOP_PERIOD_S)
        _log.info("event=stopped zero_setpoints=%d", SHUTDOWN_STOP_SETPOINTS)

    async def _receive(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            try:
                event = await self.transport.recv()
            except (TransportError, EOFError) as exc:
                if not stop.is_set():  # poses stop now: the safety layer brings the rover to rest
                    _log.error("event=link_closed error=%r", str(exc))
                return
            self._on_event(event)

    def _on_event(self, event: object) -> None:
        if isinstance(event, PoseSample):
            rejection = self.control.on_pose(event)
            if rejection is not None:
                self._limited.log(logging.WARNING, "pose_rejected", "reason=%r", rejection)
            else:
                self._speed_mps = event.speed_mps  # telemetry only
        elif isinstance(event, VehicleStatus):
            self._on_vehicle(event)
        elif isinstance(event, GlobalOrigin):
            self.origin = event
        elif isinstance(event, LinkNotice):
            self._limited.log(logging.INFO, "vehicle_text", "text=%r", event.text)
        elif isinstance(event, VehicleSteering):
            if self.config.limits.steering == "auto":
                self.control.set_steering(event.kind)
            _log.info("event=steering_detected kind=%s from=%s used=%s", event.kind,
                      event.evidence, self.config.limits.steering == "auto")

    def _on_vehicle(self, status: VehicleStatus) -> None:
        last = self._last_vehicle_s
        gap_s = 0.0 if last is None else status.stamp_s - last
        reboots = self.transport.counters.extra.get("autopilot_reboots", 0)
        # A reboot: the vehicle's boot clock went back, or it went quiet for more than
        # a heartbeat and came back disarmed (a pilot's mode change keeps it armed).
        # ... or it reports INITIALISING again, having been up: with heartbeats at 10 Hz
        # a quick reboot leaves no gap, and its boot clock is seen only in the next pose.
        previous = self._vehicle
        again = (status.mode_name == INITIALISING and previous is not None
                 and previous.mode_name != INITIALISING)
        rebooted = (reboots != self._reboots_seen or again
                    or (gap_s > REBOOT_GAP_S and not status.armed))
        if rebooted:
            _log.warning("event=vehicle_rebooted silent_s=%.1f mode=%s armed=%d", gap_s,
                         status.mode_name, status.armed)
        self._reboots_seen = reboots
        self._last_vehicle_s = status.stamp_s
        self._vehicle = status  # telemetry only; safety keeps its own
        if self.control.on_vehicle(status, rebooted):
            self._engage_wanted.set()  # auto_engage: the reboot ended an engagement in force

    def _on_mavlink(self, msg: MavMessage, link: MavlinkLink) -> None:
        if self.missions is not None:
            self.missions.handle(msg, link)
        if self.telemetry is not None:
            self.telemetry.handle(msg, link)
        if self.params is not None:
            self.params.handle(msg, link)
        self.ftp.handle(msg, link)

    def _on_mission(self, mission: Mission, absent: str | None = None) -> None:
        waypoints = () if mission.is_empty else mission.waypoints_enu
        want_engage = self._load_mission(mission, absent=absent)
        self._progress_wp = None  # a new mission: its progress is written whatever it was
        self._save_progress(mission.start_index)
        _log.info("event=mission_loaded waypoints=%d start_seq=%d state=%s", len(waypoints),
                  mission.start_seq, self.control.state.name.lower())
        if want_engage:
            self._engage_wanted.set()

    def _save_progress(self, waypoint: int) -> None:
        """Remember the waypoint being driven to (for mission.on_start: resume), off the loop."""
        if waypoint == self._progress_wp:
            return
        self._progress_wp = waypoint
        future = self._progress_writer.submit(Progress(self._fingerprint, waypoint))
        future.add_done_callback(self._progress_saved)

    def _progress_saved(self, future: Future[None]) -> None:
        error = future.exception()  # (called in the writer's thread: only log)
        if error is not None:
            self._limited.log(logging.ERROR, "progress_save_failed", "error=%r", str(error))

    def _save_signing(self, data: dict[str, Any] | None = None) -> None:
        window = self.replay_window
        if data is None:
            if window is None or not window.changed:
                return
            data = window.snapshot()
        try:
            self._signing_path().parent.mkdir(parents=True, exist_ok=True)
            write_snapshot(self._signing_path(), data)
        except OSError as exc:  # a full disk: replays after a restart are the risk, not steering
            self._limited.log(logging.ERROR, "signing_save_failed", "error=%r", str(exc))

    async def _persist_signing(self, stop: asyncio.Event) -> None:
        """Save the replay window every SIGNING_SAVE_PERIOD_S if it changed: the
        snapshot is taken on the loop, the file written (fsync) in a thread."""
        window = self.replay_window
        while window is not None and not stop.is_set():
            await asyncio.sleep(SIGNING_SAVE_PERIOD_S)
            if window.changed:
                await asyncio.to_thread(self._save_signing, window.snapshot())

    async def _poll_missions(self, stop: asyncio.Event) -> None:
        period = 1.0 / MISSION_POLL_HZ
        while not stop.is_set():
            if self.missions is not None:
                self.missions.poll(MISSION_CLOCK())
            if self.follower is not None:
                self.follower.poll(MISSION_CLOCK())
            await asyncio.sleep(period)  # real time, like the mission server's clock

    async def _engage_loop(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            await self._engage_wanted.wait()
            self._engage_wanted.clear()
            reason = self.control.engage_reason(self.clock.now())
            if reason is None:  # no mission, or engaged already
                continue
            _log.info("event=engaging reason=%r", reason)
            try:
                async with asyncio.timeout(ENGAGE_TIMEOUT_S):
                    await self.transport.engage()
            except (TimeoutError, TransportError) as exc:
                _log.warning("event=engage_failed error=%r", str(exc))

    # ----------------------------------------------------------------- the tick

    def _service_builds(self, now: float) -> None:
        """Take a path built off the tick; start building the next requested one.

        Paths are built in the worker process (:mod:`.worker`): their cost grows with
        the mission and must not delay a tick (a 65 ms build at --speedup 5 once made
        the first tick look like a stale pose). A built path comes back as arrays
        (:class:`~neurotrack.path_transfer.PathTables`) and is loaded in slices
        (:meth:`_load_path`) before it is installed.
        """
        if self._build is not None and self._build[1].done():
            request, future = self._build
            self._build = None
            exc = future.exception()
            if exc is None:
                self._loading = (request, WaypointPath.assemble(future.result()))
            else:
                self.control.install_path(request, _undrivable(exc), now)
        if self._build is None and self._loading is None:
            wanted = self.control.claim_request()
            if wanted is not None:
                build = asyncio.get_running_loop().run_in_executor(self._worker,
                                                                   wanted.build_tables)
                self._build = (wanted, build)

    def _load_path(self, now: float) -> None:
        """Load the built path's tables for up to PATH_LOAD_SLICE_S; install it when done."""
        if self._loading is None:
            return
        request, steps = self._loading
        began = time.perf_counter()
        result: WaypointPath | ValueError
        try:
            while time.perf_counter() - began < PATH_LOAD_SLICE_S:
                next(steps)
            return
        except StopIteration as done:
            result = done.value
        except Exception as exc:  # a bug, or out of memory: as a build that failed
            result = _undrivable(exc)
        self._loading = None
        self.control.install_path(request, result, now)

    async def _tick(self, timing: TickTiming) -> None:
        problem = self.transport.link_problem
        if problem != self._link_problem:
            self._link_problem = problem
            self.control.on_link(problem)
        self._service_builds(timing.now_s)
        if self.live.tracker_pending and self.live.apply_pending() is not None:
            self._notify("neurotrack: controller parameters applied", int(Severity.INFO))
        began = time.perf_counter()
        record = self.control.tick(timing)
        compute_s = time.perf_counter() - began  # the control work, not the send syscall
        self._service_builds(timing.now_s)
        self.stats.record(timing, compute_s, record.pose_age_s)
        try:
            await self.transport.send(record.command)
        except (TransportError, OSError, ValueError) as exc:
            self.send_errors += 1
            self._limited.log(logging.ERROR, "send_failed", "error=%r", str(exc))
        self.last_record = record
        self._report(record, timing, compute_s)
        self._load_path(timing.now_s)  # (after the send: the command is not delayed)

    def _report(self, record: TickRecord, timing: TickTiming, compute_s: float) -> None:
        for tr in record.transitions:
            _log.log(SEVERITY_LEVEL.get(tr.severity, logging.INFO),
                     "event=state old=%s new=%s reason=%r", tr.old.name.lower(),
                     tr.new.name.lower(), tr.reason)
            if tr.reason == StopReason.MISSION_DONE.value:
                self._save_progress(self._mission_len)
        if record.state == "tracking" and record.waypoint_index is not None:
            self._save_progress(record.waypoint_index)
        if timing.missed:
            self._limited.log(logging.WARNING, "overrun", "missed=%d total=%d", timing.missed,
                              self.stats.missed)
        if self.runlog is not None:
            try:
                self.runlog.write(record, compute_s)
            except OSError as exc:  # a full disk must not stop the control loop
                _log.error("event=run_log_failed path=%s error=%r", self.runlog.path, str(exc))
                with contextlib.suppress(OSError):
                    self.runlog.close()
                self.runlog = None
        if self.telemetry is not None:
            try:
                current = self._publish_progress(record)
                self.telemetry.publish(self.snapshot(record, current), record.t)
            except Exception as exc:  # telemetry is a report, never a reason to stop steering
                self._limited.log(logging.ERROR, "telemetry_failed", "error=%r", str(exc))
        now_real = time.monotonic()
        self.notifier.tick_completed(now_real)
        if now_real - self._last_status_real_s >= STATUS_PERIOD_S:
            self._last_status_real_s = now_real
            self.notifier.status(self._status_text())
            self._report_pose_rate()

    def _report_pose_rate(self) -> None:
        """Log the measured pose rate when first known and when it moves by a quarter."""
        rate = self.control.pose_rate_hz
        last = self._pose_rate_logged
        if rate is None or (last is not None and abs(rate - last) <= 0.25 * last):
            return
        self._pose_rate_logged = rate
        _log.info("event=pose_rate rate_hz=%.1f hold_after_s=%.3f", rate,
                  self.control.hold_after_s)

    def _publish_progress(self, record: TickRecord) -> int | None:
        """MISSION_CURRENT and MISSION_ITEM_REACHED for this tick; returns the current
        item's seq (None without a mission)."""
        if self.progress is None:
            return self._item_seq(record.waypoint_index)
        vehicle = self._heard_vehicle(record.t)  # a lost vehicle's mode is unknown, not stale
        current = self.progress.update(
            record.t, tracking=record.state == "tracking", waypoint_index=record.waypoint_index,
            reached_index=record.reached_index, complete=record.mission_complete,
            guided=None if vehicle is None else vehicle.guided)
        return current.seq if self._mission_view.items else None

    def snapshot(self, record: TickRecord, current_seq: int | None = None) -> StatusSnapshot:
        """The telemetry snapshot of a tick (nothing about a vehicle that is gone).

        ``current_seq``: the current item as MISSION_CURRENT says it (default: the
        waypoint being driven to, if any).
        """
        err = record.error
        vehicle, pose = self._vehicle, record.pose
        if current_seq is None:
            current_seq = self._item_seq(record.waypoint_index)
        snap = StatusSnapshot(
            state=record.state, cross_track_m=record.cross_track_m,
            pos_error_m=None if err is None else math.hypot(err.e_d, err.e_l),
            rate_hz=self.stats.rate_hz(record.t), missed_ticks=self.stats.missed,
            rejected_poses=self.rejected_poses,
            waypoint_index=current_seq,
            pose_age_s=record.pose_age_s, progress=record.progress,
            engaged=record.engaged, reason=record.reason, severity=record.severity,
            mode=None if vehicle is None else vehicle.custom_mode,
            armed=None if vehicle is None else vehicle.armed,
            vehicle_age_s=None if vehicle is None else max(record.t - vehicle.stamp_s, 0.0),
            x_m=None if pose is None else pose.x, y_m=None if pose is None else pose.y,
            speed_mps=None if pose is None else self._speed_mps,
            command_speed_mps=record.command.v)
        return snap if self._heard_vehicle(record.t) is not None else snap.without_vehicle()

    def _heard_vehicle(self, now: float) -> VehicleStatus | None:
        """The last vehicle status, or None if none was heard for safety.vehicle_timeout_s."""
        vehicle = self._vehicle
        if vehicle is None or now - vehicle.stamp_s > self.config.safety.vehicle_timeout_s:
            return None
        return vehicle

    def _item_seq(self, waypoint_index: int | None) -> int | None:
        """The mission seq of a waypoint index (ground stations count items, home = 0)."""
        if waypoint_index is None:
            return None
        seqs = self._mission_seqs
        return seqs[waypoint_index] if 0 <= waypoint_index < len(seqs) else None

    @property
    def rejected_poses(self) -> int:
        """Poses rejected by the transport (non-finite, bad source/CRC) or by safety."""
        return self.control.rejected_poses + self.transport.counters.poses_rejected

    @property
    def state(self) -> State:
        """The safety state."""
        return self.control.state

    def _status_text(self) -> str:
        now = self.clock.now()
        reason = f" reason={self.control.reason}" if self.control.reason else ""
        pose_hz = self.control.pose_rate_hz
        pose = f" pose_hz={pose_hz:.0f}" if pose_hz is not None else ""
        return (f"state={self.control.state.name.lower()} rate_hz={self.stats.rate_hz(now):.0f} "
                f"missed={self.stats.missed} rejected={self.rejected_poses}{pose}{reason}")
