"""One control tick's logic: safety, the reference, the tracker, the final guard.

:class:`ControlLoop` is a plain class (no asyncio, no I/O) that the fixed-rate
pump (:mod:`.scheduler`) drives with :class:`~.scheduler.TickTiming` values;
each tick returns a :class:`TickRecord`. Waypoint paths are built inside the
tick or, with ``defer_builds``, off it from a :class:`PathRequest`.
"""

from __future__ import annotations

import logging
import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

from neurotrack.controllers import Tracker
from neurotrack.geometry import STOP, Command, DesiredState, Pose, TrackingError, tracking_error
from neurotrack.governor import ReferenceGovernor
from neurotrack.rover import RoverLimits, clamp_command
from neurotrack.waypoints import PathLimits, WaypointPath

from ..transports.base import LinkEvent, PoseSample, VehicleStatus
from .safety import SafetyMonitor, State, StopReason, Transition
from .scheduler import TickTiming

# The logger keeps the name these lines had before the module was split out of
# loop.py, so log filters and configurations that name it keep working.
_log = logging.getLogger(__name__)
_MAX_DT_S = 0.1  # a tick after a long stall still integrates at most this much (PX4 clamps dt)
START_OFFSET_M = 0.1  # a path built off the tick is used if the rover is this close to its start
TAKEOVER_OFFSET_M = 2.0  # ... or this close for a takeover (moving on; the reference starts
#                          at the rover's projection, not behind it)


@dataclass(frozen=True, slots=True)
class TickRecord:
    """What one control tick saw and did (a run-log row, a telemetry sample).

    Attributes:
        t: clock time of the tick [s].
        state: safety state name ("idle", "tracking", "stopping", "holding").
        pose: the pose used (None if there is none).
        pose_age_s: its age [s].
        ref: the desired state (None when not tracking).
        error: tracking error of eq 3 (None when not tracking).
        cross_track_m: distance from the path [m] (None when not tracking).
        command: the command sent (after the final guard).
        jitter_s: tick start minus its deadline [s].
        waypoint_index: index of the mission waypoint being driven to.
        progress: mission progress 0..1 (None without a path).
    """

    t: float
    state: str
    pose: Pose | None
    pose_age_s: float | None
    ref: DesiredState | None
    error: TrackingError | None
    cross_track_m: float | None
    command: Command
    jitter_s: float
    waypoint_index: int | None = None
    progress: float | None = None


@dataclass(frozen=True, slots=True)
class PathRequest:
    """A waypoint path to build off the control tick (``ControlLoop(defer_builds=True)``).

    Immutable inputs only, so :meth:`build` may run in a worker thread.

    Attributes:
        generation: which request this is (a newer one supersedes it).
        points: the path's points, the rover's position first [m, ENU].
        limits: how the points become a path.
        start_speed_mps: path speed at its start [m/s] (0 from rest, v for a takeover).
        start_heading_rad: path heading at its start (the rover's) [rad].
        start_pose: the rover's pose the request was made from.
        first_wp: mission index of the path's second point.
    """

    generation: int
    points: tuple[tuple[float, float], ...]
    limits: PathLimits
    start_speed_mps: float
    start_heading_rad: float
    start_pose: Pose
    first_wp: int

    def build(self) -> WaypointPath:
        """Build the path (pure computation; raises ValueError for an undrivable one)."""
        return WaypointPath.build(self.points, self.limits, self.start_speed_mps,
                                  self.start_heading_rad)


class ControlLoop:
    """One control tick's logic: safety, the reference, the tracker, the final guard.

    A plain class (no asyncio, no I/O), fed events and :class:`TickTiming` values.

    Building a waypoint path costs time that grows with the mission (milliseconds
    for a few points, more for hundreds). With ``defer_builds`` no tick builds
    one: the tick that needs a path files a :class:`PathRequest`, the owner
    (the daemon) takes it with :meth:`claim_request`, builds it elsewhere (a worker
    thread) and hands the result to :meth:`install_path` between ticks. Until
    then a start from rest sends zero (the safety state is already TRACKING, every
    safety check applies), and a takeover keeps driving the old path. A path from
    rest is used only if the rover is still within ``START_OFFSET_M`` of the pose
    it was built from, a takeover's within ``TAKEOVER_OFFSET_M`` (the rover drove
    on meanwhile, v times the build time, along the path's first leg: the
    reference starts at its projection); otherwise it is built again from the
    newest pose.

    Args:
        tracker: the tracker (chosen by ``controller.type``).
        safety: the state machine.
        path_limits: how waypoints become a path.
        rover_limits: every command is clamped to these, and its change per tick to
            their accelerations.
        max_lead_m: the governor's lead limit [m].
        hold_after_s: a pose older than this (but not yet stale) is not fed to the
            tracker: the last command is held, so the loop never chases a pose that
            stopped updating (its error would only grow) [s].
        defer_builds: build paths off the tick (see above); False = inside the tick.
    """

    def __init__(self, tracker: Tracker, safety: SafetyMonitor, path_limits: PathLimits,
                 rover_limits: RoverLimits, max_lead_m: float,
                 hold_after_s: float = 0.06, defer_builds: bool = False) -> None:
        self.tracker = tracker
        self.defer_builds = defer_builds
        self._generation = 0
        self._awaited: PathRequest | None = None  # the request whose path is awaited
        self._claimed = False
        self.path_builds = 0  # paths built (inline) or requested (deferred)
        self.hold_after_s = hold_after_s
        self.safety = safety
        self.path_limits = path_limits
        self.rover_limits = rover_limits
        self.max_lead_m = max_lead_m
        self.waypoints: tuple[tuple[float, float], ...] = ()
        self.governor: ReferenceGovernor | None = None
        self._first_wp = 0  # mission index of the path's second point
        self._takeover = False
        self.path_errors = 0
        self.controller_faults = 0
        self.transitions: list[Transition] = []

    # ----------------------------------------------------------------- events

    def on_event(self, event: LinkEvent) -> None:
        """Feed a link event to the safety layer."""
        if isinstance(event, PoseSample):
            if not self.safety.on_pose(event):
                _log.debug("event=pose_rejected reason=%r", self.safety.last_rejection)
        elif isinstance(event, VehicleStatus):
            self.safety.on_vehicle(event)

    def set_mission(self, waypoints_enu: Sequence[tuple[float, float]], start_index: int) -> None:
        """Load a mission (empty = cleared); a running one is taken over without a jump."""
        self.waypoints = tuple((float(x), float(y)) for x, y in waypoints_enu)
        self._first_wp = min(max(start_index, 0), len(self.waypoints))
        has = self._first_wp < len(self.waypoints)
        self._takeover = has and self.safety.state is State.TRACKING
        if not self._takeover:
            self.governor = None
        self._awaited = None  # a path for the previous mission is not wanted any more
        self.safety.on_mission(has)

    # ----------------------------------------------------------------- tick

    def tick(self, timing: TickTiming) -> TickRecord:
        """Run one tick; returns what happened (the command is already guarded)."""
        now, dt = timing.now_s, min(timing.dt_s, _MAX_DT_S)
        state = self.safety.update(now)
        self._on_transitions(now)
        pose = self.safety.last_pose
        ref = error = cross = None
        tracker_cmd: Command | None = None
        if state is State.TRACKING and pose is not None:
            ref, tracker_cmd, cross = self._track(pose, dt, now)
            if ref is not None:
                error = tracking_error(pose, ref)
        last_sent = self.safety.last_command  # before command() replaces it
        cmd = self._guard(self.safety.command(tracker_cmd, dt), dt, last_sent)
        self.safety.record_sent(cmd)
        self._on_transitions(now)
        gov = self.governor
        return TickRecord(now, self.safety.state.name.lower(), pose, self.safety.pose_age_s(now),
                          ref, error, cross, cmd, timing.jitter_s, self._waypoint_index(),
                          None if gov is None else gov.progress)

    def _on_transitions(self, now: float) -> None:
        for tr in self.safety.drain_transitions():
            self.transitions.append(tr)
            if tr.new is State.TRACKING:
                self._begin(tr.resume, now)
            else:
                self._awaited = None  # not tracking: a path being built is not wanted

    def _begin(self, resume: bool, now: float) -> None:
        """Entering TRACKING: from rest, tracker reset; the path from the rover's pose."""
        pose = self.safety.last_pose
        self.tracker.reset()
        self._takeover = False
        if pose is None:
            return
        if resume and self.governor is not None:
            self.governor.reset_from(pose)
            return
        self._build_path(pose, start_speed_mps=0.0, now=now)
        if self._awaited is not None:
            self.governor = None  # from rest: zero until the new path is installed

    def _remaining(self) -> tuple[tuple[float, float], ...]:
        gov = self.governor
        if gov is None:
            return self.waypoints[self._first_wp:]
        index = self._waypoint_index()
        return self.waypoints[index:] if index is not None else ()

    def _build_path(self, pose: Pose, start_speed_mps: float, now: float) -> None:
        remaining = self._remaining()
        self._submit(pose, start_speed_mps, remaining, len(self.waypoints) - len(remaining), now)

    def _submit(self, pose: Pose, start_speed_mps: float,
                remaining: Sequence[tuple[float, float]], first_wp: int, now: float) -> None:
        """Build the path from ``pose`` through ``remaining`` now, or file the request."""
        self._generation += 1
        request = PathRequest(self._generation, ((pose.x, pose.y), *remaining),
                              self.path_limits, start_speed_mps, pose.theta, pose, first_wp)
        self.path_builds += 1
        if self.defer_builds:
            self._awaited, self._claimed = request, False
            return
        try:
            path = request.build()
        except ValueError as exc:
            self._reject_path(exc, now)
            return
        self._use_path(request, path)

    def _reject_path(self, exc: ValueError, now: float) -> None:
        self.path_errors += 1
        _log.warning("event=path_rejected reason=%r", str(exc))
        self.governor = None
        self.safety.mission_done(now)
        self.safety.reason = f"mission not drivable: {exc}"

    def _use_path(self, request: PathRequest, path: WaypointPath) -> None:
        self._first_wp = request.first_wp
        self.governor = ReferenceGovernor(path, self.max_lead_m)

    @property
    def awaiting_path(self) -> bool:
        """A path requested off the tick has not been installed yet."""
        return self._awaited is not None

    def claim_request(self) -> PathRequest | None:
        """The path request to build now, once (None if there is none or it is claimed)."""
        if self._awaited is None or self._claimed:
            return None
        self._claimed = True
        return self._awaited

    def install_path(self, request: PathRequest, result: WaypointPath | ValueError,
                     now: float) -> bool:
        """Hand over a built path (or the ValueError that building it raised), between ticks.

        Returns True if it is now the path being tracked. A superseded request (new
        mission, left TRACKING) is dropped; a rover that has moved more than
        ``START_OFFSET_M`` from the request's pose gets a new request instead.
        """
        if request is not self._awaited or self.safety.state is not State.TRACKING:
            return False
        self._awaited = None
        if isinstance(result, ValueError):
            self._reject_path(result, now)
            return False
        pose = self.safety.last_pose
        if pose is None:
            return False
        start = request.start_pose
        moving = request.start_speed_mps > 0.0
        limit_m = TAKEOVER_OFFSET_M if moving else START_OFFSET_M
        if math.hypot(pose.x - start.x, pose.y - start.y) > limit_m:
            speed = 0.0  # again from the newest pose, at the speed the rover has now
            if request.start_speed_mps > 0.0:
                speed = min(max(self.safety.last_command.v, 0.0),
                            self.path_limits.cruise_speed_mps)
            self._submit(pose, speed, request.points[1:], request.first_wp, now)
            return False
        self._use_path(request, path=result)
        if moving and self.governor is not None:
            # The rover drove on while the path was built: start the reference at its
            # projection (at the path's own speed there), not a few cm behind it.
            self.governor.start_at(pose)
        return True

    def _track(self, pose: Pose, dt: float,
               now: float) -> tuple[DesiredState | None, Command | None, float | None]:
        if self._takeover:
            old, self.governor = self.governor, None  # the new mission, from the rover
            v_now = min(max(self.safety.last_command.v, 0.0), self.path_limits.cruise_speed_mps)
            self._build_path(pose, v_now, now)
            if self._awaited is not None:
                self.governor = old  # keep driving the old path until the new one is ready
            self._takeover = False
        gov = self.governor
        if gov is None:
            return None, None, None
        age = self.safety.pose_age_s(now)
        if age is not None and age > self.hold_after_s:
            return None, self.safety.last_command, None  # no new pose: hold, do not chase
        try:
            desired = gov.advance(dt, pose)
            cmd = self.tracker.step(pose, desired, dt)
        except ValueError as exc:
            self.controller_faults += 1
            _log.error("event=controller_fault error=%r", str(exc))
            self.safety.stop(StopReason.CONTROLLER_FAULT, now)
            return None, None, None
        # The governor has just projected the rover onto the path near its last
        # projection (so a crossing leg cannot capture it): the distance to that
        # point is the cross-track error, without a second, whole-path search.
        on_x, on_y, _, _ = gov.path.geometry_at_s(gov.robot_s_m)
        cross = math.hypot(pose.x - on_x, pose.y - on_y)
        self.safety.check_cross_track(cross, now)
        if gov.done and self._awaited is None:  # (a takeover's new path is on its way)
            self.safety.mission_done(now)
        return desired, cmd, cross

    def _guard(self, cmd: Command, dt: float, last: Command) -> Command:
        """The last line before the wire: finite, within limits, no jumps while moving."""
        if not cmd.is_finite():
            self.controller_faults += 1
            return STOP
        limited = clamp_command(self.rover_limits, cmd)
        if self.safety.state is not State.TRACKING:
            return limited  # stopping ramps at the limits itself; idle/holding send zero
        dv = self.rover_limits.max_accel_mps2 * dt
        dw = self.rover_limits.max_yaw_accel_rad_s2 * dt
        return Command(min(max(limited.v, last.v - dv), last.v + dv),
                       min(max(limited.w, last.w - dw), last.w + dw))

    def _waypoint_index(self) -> int | None:
        gov = self.governor
        if gov is None:
            return None
        passed = gov.robot_s_m + self.path_limits.arrival_tolerance_m
        # The first waypoint after the first whose arc length is beyond ``passed``
        # (waypoint_s never decreases): a bisection, not a scan of the mission.
        ws = gov.path.waypoint_s
        j = bisect_right(ws, passed, 1)
        if j < len(ws):
            return min(self._first_wp + j - 1, len(self.waypoints) - 1)
        return len(self.waypoints) - 1 if self.waypoints else None
