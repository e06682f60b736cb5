"""One control tick, as one pass: pose in -> safety decision -> reference -> tracker -> limits.

:class:`ControlLoop` composes the steps, each the owner of its own state, and
runs them in order once per tick (the shape of Nav2's
``computeVelocityCommands(pose, velocity) -> cmd``)::

    pose in     PoseGate.latest           the last accepted pose     (safety.py)
                PoseRate                  how fast they arrive       (pose_rate.py)
    decision    SafetyMonitor.update      state, reason, stop cause  (safety.py)
    reference   MissionReference.advance  mission, path, governor    (reference.py)
    tracker     Tracker.step              the controller's state     (neurotrack.trackers_*)
    limits      CommandLimiter.limit      the last command sent      (limits.py)

Each step reads what the earlier ones hand it and writes only its own fields;
the tick returns a :class:`TickRecord` (what it saw and did: the command to send,
the state changes, a run-log row, a telemetry sample). The daemon drives it
through :class:`ControlSurface`. No asyncio, no I/O: the fixed-rate pump
(:mod:`.scheduler`) calls it with :class:`~.scheduler.TickTiming` values.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from neurotrack.controllers import Tracker
from neurotrack.geometry import (
    Command,
    DesiredState,
    Pose,
    TrackingError,
    tracking_error,
    wrap_angle,
)
from neurotrack.rover import RoverLimits
from neurotrack.waypoints import PathLimits, WaypointOptions, WaypointPath

from ..transports.base import PoseSample, VehicleStatus
from .engagement import MissionOrigin
from .limits import CommandLimiter
from .pose_rate import HoldRule, PoseRate
from .reference import Install, MissionReference, PathRequest
from .safety import PoseGate, SafetyMonitor, SafetyParams, Severity, State, StopReason, Transition
from .scheduler import TickTiming

_log = logging.getLogger(__name__)
_MAX_DT_S = 0.1  # a tick after a long stall still integrates at most this much (PX4 clamps dt)


@dataclass(frozen=True, slots=True)
class TickRecord:
    """What one control tick saw and did (the command to send, a run-log row, a telemetry sample).

    Attributes:
        t: clock time of the tick [s].
        state: safety state name ("idle", "tracking", "stopping", "holding", "waiting").
        pose: the pose used (None if there is none).
        pose_age_s: its age [s].
        ref: the desired state (None when not tracking).
        error: tracking error of eq 3 (None when not tracking).
        cross_track_m: distance from the path [m] (None when not tracking).
        command: the command to send (after the final guard).
        jitter_s: tick start minus its deadline [s].
        waypoint_index: index of the mission waypoint being driven to.
        progress: mission progress 0..1 (None without a path).
        reason: why the daemon is in this state (None while tracking).
        engaged: the vehicle was GUIDED, armed and heard from.
        rejected_poses: pose samples the gate has refused so far (count).
        transitions: the state changes since the previous tick (oldest first).
        severity: MAV_SEVERITY with which the state and reason are announced.
        reached_index: index of the last mission waypoint reached (None: none yet).
        mission_complete: the mission ended by arriving at its last waypoint.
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
    reason: str | None = None
    engaged: bool = False
    rejected_poses: int = 0
    transitions: tuple[Transition, ...] = ()
    severity: int = int(Severity.INFO)
    reached_index: int | None = None
    mission_complete: bool = False


class ControlSurface(Protocol):
    """What the daemon uses of the control loop, and all it may use (mypy holds it to it)."""

    @property
    def state(self) -> State: ...

    @property
    def reason(self) -> str | None: ...

    @property
    def rejected_poses(self) -> int: ...

    @property
    def pose_rate_hz(self) -> float | None: ...

    @property
    def hold_after_s(self) -> float: ...

    @property
    def pose_stamp_s(self) -> float | None: ...

    def on_pose(self, sample: PoseSample) -> str | None: ...

    def on_vehicle(self, status: VehicleStatus, rebooted: bool = False) -> bool: ...

    def on_link(self, problem: str | None) -> None: ...

    def set_mission(self, waypoints_enu: Sequence[tuple[float, float]], start_index: int,
                    options: Sequence[WaypointOptions] | None = None,
                    seqs: Sequence[int] | None = None,
                    origin: MissionOrigin = MissionOrigin.COMMANDED,
                    rejoin: bool = False, absent: str | None = None) -> bool: ...

    def engage_reason(self, now: float) -> str | None: ...

    def retune(self, rover_limits: RoverLimits, safety: SafetyParams, path_limits: PathLimits,
               max_lead_m: float, speed_lag_s: float) -> bool: ...

    def replace_tracker(self, tracker: Tracker) -> bool: ...

    def set_steering(self, kind: str | None) -> None: ...

    def tick(self, timing: TickTiming) -> TickRecord: ...

    def claim_request(self) -> PathRequest | None: ...

    def install_path(self, request: PathRequest, result: WaypointPath | ValueError,
                     now: float) -> bool: ...


_Tracked = tuple[DesiredState | None, Command | None, float | None]


def _turned_round(pose: Pose) -> Pose:
    """The rover facing the other way: the virtual rover that drives a reverse forwards."""
    return Pose(pose.x, pose.y, wrap_angle(pose.theta + math.pi))


def _no_backing_up(wanted: Command, pose: Pose, desired: DesiredState) -> Command:
    """The tracker's command, but never reverse while the rover faces along the path
    (a non-finite one is left to the limiter, which counts it).

    Every path is driven forwards; the paper's law asks for reverse whenever the
    along-track error is negative. Where that happened was the end of a mission: a
    rover that overran the stopped reference by centimetres was sent back at up to
    0.11 m/s and, on ArduPilot's SITL car, rolled backwards for seconds after the stop
    (docs/ARDUPILOT.md, "The stop"). So a rover within 90 degrees of the path's
    heading that got ahead of its reference waits for it at v = 0 (and the governor
    finishes one past the end's finish line). Facing away from the path, the reverse
    is kept: it is how a car, which cannot turn on the spot, gets its heading back (at
    2 m/s a wide corner left the SITL car 107 degrees off, and a forward-only car
    stood there for good).
    """
    if not wanted.v < 0.0 or abs(wrap_angle(desired.theta - pose.theta)) > 0.5 * math.pi:
        return wanted
    return Command(0.0, wanted.w)


class ControlLoop:
    """The steps of a tick, and the pass that runs them (see the module docstring).

    The steps are public for tests and tools, read-only by convention; the daemon
    uses only :class:`ControlSurface`.

    Args:
        poses: pose in (validation; the last accepted pose).
        safety: the state machine.
        reference: the mission and its path.
        tracker: the tracker (chosen by ``controller.type``).
        limiter: the final guard (limits, slew, the stopping ramp).
        hold_after_s: a pose older than this (but not yet stale) is not fed to the
            tracker: the last command is held, so the loop never chases a pose that
            stopped updating (its error would only grow) [s]. With ``hold_rule``
            this is the value until the pose rate has been measured.
        hold_rule: recompute ``hold_after_s`` from the measured pose rate
            (:mod:`.pose_rate`); None keeps it fixed.
        steering: "car", "skid" or None (unknown, planned as a car); see
            :meth:`set_steering`.
        speed_lag_s: how long the vehicle's speed trails its command [s]. While the
            reference decelerates, the command leads it by that much (it gets the
            reference's slowing over the next ``lag`` s, v(t + lag) - v(t)), so the
            rover stops where the path does instead of ``lag * v`` past it; 0: no
            lead. Not v + lag * a, the first-order lag's feed-forward: that steps
            with the path's acceleration, and on ArduPilot's car the step made the
            stop's sharpest deceleration (0.76 m/s^2 on a 0.5 path). Once the reference
            will be at rest within the lag, the command is 0: a small positive one
            (the tracker closing its last centimetres) made ArduPilot's car brake
            through zero and roll back at 0.17 m/s. Only on the way down:
            on the way up, a command leading ArduPilot's speed loop made the SITL
            car overshoot the cruise more and wobble its yaw at the start, while a
            late start costs nothing at the stop (docs/ARDUPILOT.md, "The stop").
    """

    def __init__(self, *, poses: PoseGate, safety: SafetyMonitor, reference: MissionReference,
                 tracker: Tracker, limiter: CommandLimiter, hold_after_s: float = 0.06,
                 hold_rule: HoldRule | None = None, steering: str | None = None,
                 speed_lag_s: float = 0.0) -> None:
        self.poses = poses
        self.safety = safety
        self.reference = reference
        self.tracker = tracker
        self.limiter = limiter
        self.hold_after_s = hold_after_s
        self.hold_rule = hold_rule
        self.speed_lag_s = speed_lag_s
        reference.steering = steering
        self.pose_rate = PoseRate()  # of the accepted poses
        self._step_faults = 0  # reference or tracker raised
        self._backing_up = False  # this tick's step was a reverse start's

    # ----------------------------------------------------------------- the surface

    @property
    def state(self) -> State:
        """The safety state."""
        return self.safety.state

    @property
    def reason(self) -> str | None:
        """Why the loop is in its state (None while tracking)."""
        return self.safety.reason

    @property
    def rejected_poses(self) -> int:
        """Pose samples refused by the gate (count)."""
        return self.poses.rejected

    @property
    def pose_stamp_s(self) -> float | None:
        """Stamp of the last accepted pose [s] (None before the first)."""
        latest = self.poses.latest
        return None if latest is None else latest.stamp_s

    @property
    def pose_rate_hz(self) -> float | None:
        """The measured rate of accepted poses [Hz] (None until measured)."""
        return self.pose_rate.rate_hz()

    @property
    def controller_faults(self) -> int:
        """Ticks whose reference or tracker failed, or whose command was not finite."""
        return self._step_faults + self.limiter.non_finite

    def on_pose(self, sample: PoseSample) -> str | None:
        """A pose arrived: None if accepted, else why it was refused (and counted)."""
        rejection = self.poses.accept(sample)
        if rejection is not None:
            _log.debug("event=pose_rejected reason=%r", rejection)
            return rejection
        self.pose_rate.note(sample.stamp_s)
        period = self.pose_rate.period_s()
        if self.hold_rule is not None and period is not None:
            self.hold_after_s = self.hold_rule.hold_after_s(period)
        return None

    def on_vehicle(self, status: VehicleStatus, rebooted: bool = False) -> bool:
        """The vehicle's mode and armed state arrived; True if auto_engage should act now."""
        return self.safety.on_vehicle(status, rebooted)

    def on_link(self, problem: str | None) -> None:
        """The link's last error changed ("connection refused"; None: the link is up)."""
        self.safety.on_link(problem)

    def set_mission(self, waypoints_enu: Sequence[tuple[float, float]], start_index: int,
                    options: Sequence[WaypointOptions] | None = None,
                    seqs: Sequence[int] | None = None,
                    origin: MissionOrigin = MissionOrigin.COMMANDED,
                    rejoin: bool = False, absent: str | None = None) -> bool:
        """Load a mission (empty = cleared); a running one is taken over without a jump.

        Args:
            waypoints_enu: the waypoints [m, ENU].
            start_index: the first one to drive to.
            options: one per waypoint (holds, acceptance radii, leg speeds).
            seqs: each waypoint's mission seq, to name it in errors as ground stations
                count.
            origin: found at start-up (STORED) or commanded since (the restart rules).
            rejoin: start by rejoining the leg ending at ``start_index`` (a resume).
            absent: without waypoints, why there is nothing to drive (the reason shown).

        Returns:
            True if auto_engage should engage the vehicle now.
        """
        tracking = self.safety.state is State.TRACKING
        has = self.reference.set_mission(waypoints_enu, start_index, tracking, options, seqs,
                                         rejoin)
        return self.safety.on_mission(has, origin, absent)

    def retune(self, rover_limits: RoverLimits, safety: SafetyParams, path_limits: PathLimits,
               max_lead_m: float, speed_lag_s: float) -> bool:
        """New limits and path settings, between ticks (a parameter changed).

        The limits and the safety checks use them from the next tick on. A changed path
        setting shapes every path built from now on; while tracking, the path being
        driven is built again at once from the rover, through the waypoints still
        ahead, as a takeover (no jump, the tracker keeps its state). Returns True if
        that happened.
        """
        self.limiter.limits = rover_limits
        self.speed_lag_s = speed_lag_s
        self.poses.params = safety
        self.safety.params = safety
        reference = self.reference
        changed = (path_limits, max_lead_m) != (reference.path_limits, reference.max_lead_m)
        reference.path_limits, reference.max_lead_m = path_limits, max_lead_m
        index = reference.waypoint_index
        if not changed or self.safety.state is not State.TRACKING or index is None:
            return False
        reference.set_mission(reference.waypoints, index, True, reference.options,
                              reference.seqs)
        return True

    def set_steering(self, kind: str | None) -> None:
        """Whether the vehicle turns in place ("skid") or not ("car"; None: unknown, as a
        car): it shapes the start-up turn of every path built from now on."""
        self.reference.steering = kind

    def replace_tracker(self, tracker: Tracker) -> bool:
        """Use ``tracker`` from the next tick on, if the loop is not tracking (a tracker
        is never swapped under a moving rover). Returns True if it was replaced."""
        if self.safety.state is State.TRACKING:
            return False
        self.tracker = tracker
        return True

    def engage_reason(self, now: float) -> str | None:
        """Why the vehicle should be engaged: a mission is loaded and it is not (else None)."""
        return self.safety.vehicle_reason(now) if self.safety.has_mission else None

    def claim_request(self) -> PathRequest | None:
        """The path request to build off the tick, once (see :mod:`.reference`)."""
        return self.reference.claim_request()

    def install_path(self, request: PathRequest, result: WaypointPath | ValueError,
                     now: float) -> bool:
        """Hand over a path built off the tick; True if it is now the one being tracked."""
        if self.safety.state is not State.TRACKING:
            return False  # (its request was dropped on leaving TRACKING)
        latest = self.poses.latest
        outcome = self.reference.install(request, result, None if latest is None else latest.pose,
                                         self.limiter.last.v)
        if isinstance(outcome, ValueError):
            self._not_drivable(outcome, now)
            return False
        return outcome is Install.USED

    # ----------------------------------------------------------------- the pass

    def tick(self, timing: TickTiming) -> TickRecord:
        """Run one tick; returns what happened (the command is already guarded)."""
        now, dt = timing.now_s, min(timing.dt_s, _MAX_DT_S)
        sample = self.poses.latest                                            # pose in
        stamp = None if sample is None else sample.stamp_s
        if self.safety.stall(timing.dt_s, now):  # the daemon itself did not run (safety.py)
            self.limiter.rest()
        self.safety.update(now, stamp, self.poses.rejection, self.limiter.at_rest)  # decision
        changes = self._follow(sample, now)
        ref = cross = wanted = None
        self._backing_up = False
        if self.safety.state is State.TRACKING and sample is not None:
            # The reference keeps the mission's time: it moves on by the whole gap since
            # the last tick (under pose_timeout_s, or stall() has stopped), while the
            # tracker and the limiter integrate at most _MAX_DT_S.
            elapsed = min(timing.dt_s, self.safety.params.pose_timeout_s)
            ref, wanted, cross = self._track(sample, now, dt, elapsed)    # reference, tracker
        # Speeding up, the command keeps to the path's acceleration: faster is the tracker
        # catching up, which ArduPilot's car turned into a 0.75 m/s^2 start (0.67 now).
        command = self.limiter.limit(self.safety.state, wanted, dt,            # limits
                                     self.reference.path_limits.max_accel_mps2)
        changes += self._follow(sample, now)
        pose = None if sample is None else sample.pose
        # The error the tracker saw: backing up, that of the rover turned round.
        seen = _turned_round(pose) if pose is not None and self._backing_up else pose
        error = None if ref is None or seen is None else tracking_error(seen, ref)
        return TickRecord(now, self.safety.state.name.lower(), pose,
                          None if stamp is None else now - stamp, ref, error, cross, command,
                          timing.jitter_s, self.reference.waypoint_index,
                          self.reference.progress, self.safety.reason, self.safety.engaged,
                          self.poses.rejected, tuple(changes), int(self.safety.severity),
                          self.reference.reached_index,
                          self.safety.finished_by is StopReason.MISSION_DONE)

    def _follow(self, sample: PoseSample | None, now: float) -> list[Transition]:
        """React to the state changes: entering TRACKING restarts the tracker and the path."""
        changes = self.safety.drain_transitions()
        for change in changes:
            if change.new is not State.TRACKING:
                self.reference.drop_request()  # not tracking: a path being built is not wanted
                continue
            self.tracker.reset()  # from rest
            if sample is not None:
                failure = self.reference.begin(sample.pose, change.resume)
                if failure is not None:
                    self._not_drivable(failure, now)
        return changes

    def _track(self, sample: PoseSample, now: float, dt: float,
               elapsed_s: float) -> _Tracked:
        """Reference and tracker for this tick: (desired, command, cross-track).

        ``dt`` is the tracker's step, ``elapsed_s`` the time since the last tick, by which
        the reference moves on.
        """
        pose = sample.pose
        failure = self.reference.take_over(pose, self.limiter.last.v)
        if failure is not None:
            self._not_drivable(failure, now)
            return None, None, None
        if not self.reference.has_path:
            return None, None, None  # from rest, waiting for the path: zero
        holding = now - sample.stamp_s > self.hold_after_s
        try:
            lead_s = self.speed_lag_s if getattr(self.tracker, "corrects_along_track",
                                                 True) else 0.0
            step = self.reference.advance(elapsed_s, pose, lead_s)
            if step is None:
                return None, None, None
            self._backing_up = step.reverse
            if holding:
                # No new pose: hold the last command, do not chase the aging pose. The
                # rover drives on meanwhile, so the reference does too: frozen, it came
                # back 0.34 m behind a skid at 2 m/s after a 0.2 s gap on ArduPilot,
                # and the skid rang through the next corner (docs/ARDUPILOT.md).
                return step.desired, self.limiter.last, None
            # Backing up (reverse_start): the tracker drives the virtual rover that
            # faces the way it moves (heading + pi); its speed is the real one negated,
            # its yaw rate the real one (neurotrack/reverse_start.py).
            seen = _turned_round(pose) if step.reverse else pose
            wanted = self.tracker.step(seen, step.desired, dt)
            if step.rest_ahead:  # at rest within the lag: stop asking for speed now
                wanted = Command(0.0, wanted.w)
            elif step.slowing_mps < 0.0:  # a stop's lead: the reference speed lag s on
                wanted = Command(wanted.v + step.slowing_mps, wanted.w)
            wanted = _no_backing_up(wanted, seen, step.desired)
            if step.reverse:
                wanted = Command(-wanted.v, wanted.w)
        except ValueError as exc:
            self._step_faults += 1
            _log.error("event=controller_fault error=%r", str(exc))
            self.safety.stop(StopReason.CONTROLLER_FAULT, now)
            return None, None, None
        self.safety.check_cross_track(step.cross_track_m, now)
        if step.done:
            self.safety.mission_done(now)
        return step.desired, wanted, step.cross_track_m

    def _not_drivable(self, exc: ValueError, now: float) -> None:
        self.safety.stop(StopReason.NOT_DRIVABLE, now,
                         f"{StopReason.NOT_DRIVABLE.value}: {exc}")
