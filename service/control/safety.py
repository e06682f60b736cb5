"""The safety layer: which poses to believe, and when the daemon may move the rover.

Two plain classes (no asyncio, no I/O), each the owner of its own state:

* :class:`PoseGate`, the first step of a tick: it validates each pose sample as it
  arrives and keeps the last accepted one, which every later step reads;
* :class:`SafetyMonitor`, the safety decision: a state machine fed vehicle status,
  mission changes and, once per tick, the pose's stamp and the command's rest
  state; it decides what the tick may do::

                 engaged, mission, fresh pose
     +--------+ ---------------------------------> +----------+  new mission while
     |  IDLE  |                                    | TRACKING |  tracking: takes over
     +--------+                                    +----------+  without a jump
       ^    ^                                        |      ^
       |    |        stale or rejected pose, a       |      |  fresh pose again
       |    |        stalled loop, mission done,     |      |  (resume from rest,
       |    |        cross-track abort, cleared      v      |  tracker reset), or
       |    |                                  +----------+ |  a new mission
       |    |   ramp to zero at the limits     | STOPPING | |
       |    |                                  +----------+ |
       |    |                                       | v, w  |
       |    |                                       v at 0  |
       |    |          no mission              +----------+ |
       |    +--------------------------------- | HOLDING  |-+
       |                                       +----------+
       |                                       zero setpoints keep streaming
       |
       +-- not engaged (left GUIDED, disarmed): from every state, zero at once;
           never re-engaged unless link.auto_engage

     WAITING (waiting for the autopilot): nothing heard from the vehicle yet, or
     nothing for vehicle_timeout_s; from every state, zero at once; the reason
     names what is awaited (HEARTBEAT from 1/1 on the link) and the link's last
     error. The first status heard leaves it (for IDLE, then the arrows above).

Why the limits are what they are:

* ``pose_timeout_s`` (default 0.3 s): a pose older than this is stale. At 1 m/s
  the rover moves 0.3 m blind before the stop starts; the default sits well above
  the 50 Hz pose stream's period (20 ms) so a few lost packets do not stop it.
* ``max_pose_jump_m`` (plus ``max_speed_mps`` times the gap since the last good
  sample): a larger jump between samples is not motion but a glitch; the sample is
  rejected, counted and treated like no sample (so it ages into a stop). After
  ``reanchor_after_s`` without an accepted sample the next finite one is accepted as
  a new anchor: the rover is standing still by then, and a re-localised vehicle
  must not be locked out forever.
* ``vehicle_timeout_s`` (default 3 s, the autopilot's own setpoint timeout): no
  vehicle status for that long means the link or the autopilot is gone.
* A tick that runs more than ``pose_timeout_s`` after the one before is a stop of
  its own (STALLED), even when fresh poses are waiting: the daemon itself did not
  run (SIGSTOP, a starved or swapping machine), so the rover drove on the last
  command blind and a pose queued during the gap says nothing about what it is
  doing now. Without this the first tick after a 5 s freeze could find the backlog
  already read, every pose fresh, and carry on at cruise against a rover that the
  autopilot had stopped. A gap of ``vehicle_timeout_s`` or more starts the stop at
  rest (:meth:`stall`); a shorter one ramps down from the last command, which the
  autopilot was still obeying. Either way the rover resumes from rest.
* ``abort_distance_m``: further than this from the path, tracking is not
  recovering but failing; stop and report rather than chase.

Leaving GUIDED (or disarming) drops to IDLE at once, with zero commands; the
daemon never re-engages on its own unless ``link.auto_engage`` says so. A vehicle
that is GUIDED and armed is driven only under the engage and restart rules
(:mod:`.engagement`): an engagement begun while this daemon runs, and the stored
mission as ``mission.on_start`` says; otherwise IDLE, with the rule as the reason.

How a stop ramps (at the rover's acceleration limits) is the command limiter's
(``limits.py``): the monitor only says STOPPING, and leaves it for HOLDING once the
limiter reports the command at rest.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from ..transports.base import PoseSample, VehicleStatus
from .engagement import Engagement, MissionOrigin


class State(enum.IntEnum):
    """Safety states; the values are the NT_STATE telemetry numbers."""

    IDLE = 0
    TRACKING = 1
    STOPPING = 2
    HOLDING = 3
    WAITING = 4  # waiting for the autopilot: nothing heard (yet, or for vehicle_timeout_s)


class Severity(enum.IntEnum):
    """How a state change is announced: MAVLink's MAV_SEVERITY numbers (syslog's too)."""

    ERROR = 3  # a mission aborted or failed (cross-track abort, undrivable, controller fault)
    WARNING = 4  # motion stopped by a fault that may clear (stale pose, autopilot lost)
    NOTICE = 5  # normal but significant: mission complete, cleared, the pilot took over
    INFO = 6  # normal progress: tracking, waiting at start, idle for want of a mission


class StopReason(enum.Enum):
    """Why the rover is stopping or holding; ``resumable`` ones resume by themselves."""

    STALE_POSE = "pose stale or rejected"
    STALLED = "control loop stalled"  # the daemon itself did not run (SIGSTOP, starved)
    MISSION_DONE = "mission complete"
    NOT_DRIVABLE = "mission not drivable"
    CROSS_TRACK = "cross-track error beyond abort distance"
    MISSION_CLEARED = "mission cleared"
    CONTROLLER_FAULT = "controller fault"
    SHUTDOWN = "shutting down"

    @property
    def resumable(self) -> bool:
        """True if the stop ends by itself when the cause goes away."""
        return self in (StopReason.STALE_POSE, StopReason.STALLED)

    @property
    def severity(self) -> Severity:
        """How a stop for this reason is announced."""
        if self in (StopReason.MISSION_DONE, StopReason.MISSION_CLEARED, StopReason.SHUTDOWN):
            return Severity.NOTICE
        return Severity.WARNING if self.resumable else Severity.ERROR

    @property
    def finishes_mission(self) -> bool:
        """True if the mission is over after this stop (only a new one moves the rover)."""
        return self in (StopReason.MISSION_DONE, StopReason.NOT_DRIVABLE,
                        StopReason.CROSS_TRACK)


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Limits of the pose gate and the state machine (see the module docstring for why).

    Attributes:
        pose_timeout_s: a pose older than this is stale [s].
        max_pose_jump_m: largest plausible jump between samples beyond motion [m].
        max_speed_mps: the rover's top speed, for the motion allowance [m/s].
        reanchor_after_s: accept a new anchor after this long without a good pose [s].
        vehicle_timeout_s: vehicle status older than this means disengaged [s].
        abort_distance_m: cross-track error that aborts the mission [m].
    """

    pose_timeout_s: float = 0.3
    max_pose_jump_m: float = 1.0
    max_speed_mps: float = 1.0
    reanchor_after_s: float = 3.0
    vehicle_timeout_s: float = 3.0
    abort_distance_m: float = 3.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SafetyParams.{name} must be a finite number > 0, got {value}")


@dataclass(frozen=True, slots=True)
class Transition:
    """A state change, for logs and telemetry.

    Attributes:
        old: state before.
        new: state after.
        reason: why, in words.
        stamp_s: clock time [s].
        resume: entering TRACKING after a resumable stop (the tracker must restart from rest).
        severity: how the change is announced (STATUSTEXT severity, log level).
    """

    old: State
    new: State
    reason: str
    stamp_s: float
    resume: bool = False
    severity: Severity = Severity.INFO


class PoseGate:
    """Pose in: validates pose samples and keeps the last accepted one.

    A sample is refused if it is non-finite, older than the last accepted one, or
    further from it than ``max_pose_jump_m`` plus ``max_speed_mps`` times the gap
    (unless the gap exceeds ``reanchor_after_s``: then it is a new anchor).

    Args:
        params: the limits (only the pose ones are used).
    """

    def __init__(self, params: SafetyParams) -> None:
        self.params = params
        self._latest: PoseSample | None = None
        self._rejection: str | None = None
        self.rejected = 0

    @property
    def latest(self) -> PoseSample | None:
        """The last accepted sample (None before the first)."""
        return self._latest

    @property
    def rejection(self) -> str | None:
        """Why the newest sample was refused, while no sample was accepted since (else None)."""
        return self._rejection

    def accept(self, sample: PoseSample) -> str | None:
        """Validate ``sample``; returns None if accepted, else why not (and counts it)."""
        reason = self.implausible(sample)
        if reason is not None:
            self.rejected += 1
            self._rejection = reason
            return reason
        self._latest = sample
        self._rejection = None
        return None

    def implausible(self, sample: PoseSample) -> str | None:
        """The validator alone: why ``sample`` would be refused now (None if it would not)."""
        pose = sample.pose
        if not (pose.is_finite() and math.isfinite(sample.stamp_s)):
            return f"non-finite pose {pose}"
        last = self._latest
        if last is None:
            return None
        gap_s = sample.stamp_s - last.stamp_s
        if gap_s < 0.0:
            return f"out-of-order pose ({gap_s:.3f} s older than the last)"
        if gap_s > self.params.reanchor_after_s:
            return None  # a new anchor, see the module docstring
        jump_m = math.hypot(pose.x - last.pose.x, pose.y - last.pose.y)
        allowed_m = self.params.max_pose_jump_m + self.params.max_speed_mps * gap_s
        if jump_m > allowed_m:
            return f"pose jumped {jump_m:.2f} m in {gap_s:.3f} s (allowed {allowed_m:.2f} m)"
        return None

    def age_s(self, now: float) -> float | None:
        """Age of the last accepted sample at ``now`` [s], None if there is none."""
        return None if self._latest is None else now - self._latest.stamp_s


class SafetyMonitor:
    """The state machine of the module docstring: the safety decision of a tick.

    Feed it :meth:`on_vehicle` and :meth:`on_mission` as they happen; each tick call
    :meth:`update` with the pose's stamp (state changes that depend on time), then,
    while TRACKING, :meth:`check_cross_track` / :meth:`mission_done` / :meth:`stop`
    with what the reference and the tracker found. It keeps no pose and no command.

    Args:
        params: the limits.
        awaited: what WAITING waits for, in words (the daemon: "a HEARTBEAT from
            autopilot 1/1 on udpin:127.0.0.1:14550").
        engagement: the engage and restart rules (default: MAVLink's, hold at start,
            no auto_engage).
    """

    def __init__(self, params: SafetyParams, awaited: str = "the vehicle's status",
                 engagement: Engagement | None = None) -> None:
        self.params = params
        self.awaited = awaited
        self.engagement = engagement if engagement is not None else Engagement()
        self.link_problem: str | None = None
        self.state = State.WAITING
        self.reason: str | None = self._waiting_reason(False)
        self.severity = Severity.INFO
        self.stop_reason: StopReason | None = None
        self.vehicle: VehicleStatus | None = None
        self.has_mission = False
        self.absent: str | None = None  # why there is no mission, if known
        self.mission_finished = False
        self.finished_by: StopReason | None = None  # what ended the mission, if it ended
        self._finished: tuple[str, Severity] = ("mission finished", Severity.NOTICE)
        self._off: str | None = self.reason  # disengaged_reason at the last update
        self._transitions: list[Transition] = []

    # ----------------------------------------------------------------- events

    def on_vehicle(self, status: VehicleStatus, rebooted: bool = False) -> bool:
        """Record the vehicle's mode and armed state.

        Returns:
            True if auto_engage should engage the vehicle now (the engage rules).
        """
        self.vehicle = status
        return self.engagement.on_vehicle(status, rebooted)

    def on_mission(self, has_mission: bool,
                   origin: MissionOrigin = MissionOrigin.COMMANDED,
                   absent: str | None = None) -> bool:
        """A new mission (True) or a cleared one (False) was loaded.

        Args:
            has_mission: there is a waypoint to drive to.
            origin: found at start-up or commanded since (the restart rules).
            absent: without a mission, why (the reason while idle, and the detail of a
                stop it causes; default "no mission").

        Returns:
            True if auto_engage should engage the vehicle now (the engage rules).
        """
        self.has_mission = has_mission
        self.absent = absent if absent and not has_mission else None
        self.mission_finished = False
        self.finished_by = None
        return self.engagement.on_mission(origin, has_mission)

    def on_link(self, problem: str | None) -> None:
        """The link's last error ("connection refused", "device absent"), None when fine."""
        self.link_problem = problem

    # ----------------------------------------------------------------- queries

    def pose_fresh(self, now: float, pose_stamp_s: float | None) -> bool:
        """True if a pose stamped ``pose_stamp_s`` is younger than pose_timeout_s at ``now``."""
        return pose_stamp_s is not None and now - pose_stamp_s <= self.params.pose_timeout_s

    def _waiting_reason(self, heard: bool) -> str:
        # No running numbers in it: the reason is announced each time it changes.
        lost = f": none for {self.params.vehicle_timeout_s:g} s" if heard else ""
        link = f" (link: {self.link_problem})" if self.link_problem else ""
        return f"waiting for {self.awaited}{lost}{link}"

    def vehicle_lost(self, now: float) -> bool:
        """True while nothing has been heard from the vehicle, or not for vehicle_timeout_s."""
        status = self.vehicle
        return status is None or now - status.stamp_s > self.params.vehicle_timeout_s

    def vehicle_reason(self, now: float) -> str | None:
        """Why the vehicle would not take setpoints now: lost, not GUIDED, disarmed."""
        status = self.vehicle
        if status is None or self.vehicle_lost(now):
            return self._waiting_reason(status is not None)
        if not status.guided:
            return f"vehicle in {status.mode_name}, not GUIDED"
        if not status.armed:
            return "vehicle disarmed"
        return None

    def disengaged_reason(self, now: float) -> str | None:
        """Why the daemon may not move the rover now (None if engaged): the vehicle's
        state, or the engage rules (:mod:`.engagement`)."""
        return self.vehicle_reason(now) or self.engagement.refusal()

    @property
    def engaged(self) -> bool:
        """The vehicle was engaged (GUIDED, armed, heard from) at the last :meth:`update`."""
        return self._off is None

    def drain_transitions(self) -> list[Transition]:
        """The state changes since the last call (oldest first)."""
        out, self._transitions = self._transitions, []
        return out

    # ----------------------------------------------------------------- transitions

    def _go(self, new: State, reason: str, now: float, resume: bool = False,
            detail: str | None = None, severity: Severity = Severity.INFO) -> None:
        """Enter ``new``; the transition says ``reason``, :attr:`reason` the ``detail``."""
        if new is self.state and reason == self.reason:
            return
        self._transitions.append(Transition(self.state, new, reason, now, resume, severity))
        self.state = new
        self.severity = severity
        self.reason = (detail or reason) if new is not State.TRACKING else None

    def stop(self, reason: StopReason, now: float, detail: str | None = None) -> None:
        """Begin a controlled stop (from TRACKING); other states ignore it.

        Args:
            reason: why.
            now: clock time [s].
            detail: the reason in full, reported while stopped (default: the reason's text).
        """
        if self.state is State.TRACKING:
            self.stop_reason = reason
            if reason.finishes_mission:
                self.mission_finished = True
                self.finished_by = reason
                self._finished = (detail or reason.value, reason.severity)
            self._go(State.STOPPING, reason.value, now, detail=detail, severity=reason.severity)

    def stall(self, gap_s: float, now: float) -> bool:
        """The loop ran ``gap_s`` after its previous tick: stop if that was too long.

        Returns:
            True if the stop should start at rest: the gap reached vehicle_timeout_s,
            so the autopilot's own setpoint timeout has stopped the rover already.
        """
        if gap_s <= self.params.pose_timeout_s or self.state not in (State.TRACKING,
                                                                     State.STOPPING):
            return False
        self.stop(StopReason.STALLED, now,
                  f"{StopReason.STALLED.value}: no tick for {gap_s:.2f} s")
        return gap_s >= self.params.vehicle_timeout_s

    def mission_done(self, now: float) -> None:
        """The rover reached the last waypoint: stop there."""
        self.stop(StopReason.MISSION_DONE, now)

    def check_cross_track(self, cross_track_m: float, now: float) -> None:
        """Abort when the rover is further from the path than abort_distance_m."""
        if cross_track_m > self.params.abort_distance_m or not math.isfinite(cross_track_m):
            self.stop(StopReason.CROSS_TRACK, now,
                      f"{StopReason.CROSS_TRACK.value}: {cross_track_m:.2f} m > "
                      f"{self.params.abort_distance_m:g} m")

    def update(self, now: float, pose_stamp_s: float | None, rejection: str | None = None,
               at_rest: bool = True) -> State:
        """Apply the time- and event-driven arrows; returns the state for this tick.

        Args:
            now: clock time [s].
            pose_stamp_s: stamp of the last accepted pose [s] (None: no pose yet).
            rejection: why the newest pose was refused since then, if one was.
            at_rest: the last command sent was zero (ends STOPPING).
        """
        self._off = off = self.disengaged_reason(now)
        if off is not None:
            self._disengage(off, now)
            return self.state
        if self.state is State.TRACKING:
            self._update_tracking(now, pose_stamp_s, rejection)
        if self.state is State.STOPPING and at_rest:
            self._go(State.HOLDING, self.reason or "stopped", now, severity=self.severity)
            return self.state  # at least one tick of HOLDING before anything else
        if self.state in (State.IDLE, State.HOLDING, State.WAITING):
            self._update_at_rest(now, pose_stamp_s)
        return self.state

    def _disengage(self, off: str, now: float) -> None:
        if self.vehicle_lost(now):
            # Losing a vehicle that was heard is a fault; waiting at start-up is not.
            heard = self.vehicle is not None and self.state is not State.WAITING
            self._go(State.WAITING, off, now,
                     severity=Severity.WARNING if heard else Severity.INFO)
        else:
            moving = self.state in (State.TRACKING, State.STOPPING)
            self._go(State.IDLE, off, now, severity=Severity.NOTICE if moving else Severity.INFO)

    def _update_tracking(self, now: float, pose_stamp_s: float | None,
                         rejection: str | None) -> None:
        if not self.has_mission:
            detail = None if self.absent is None else (
                f"{StopReason.MISSION_CLEARED.value}: {self.absent}")
            self.stop(StopReason.MISSION_CLEARED, now, detail)
        elif not self.pose_fresh(now, pose_stamp_s):
            detail = None if rejection is None else f"{StopReason.STALE_POSE.value}: {rejection}"
            self.stop(StopReason.STALE_POSE, now, detail)

    def _update_at_rest(self, now: float, pose_stamp_s: float | None) -> None:
        resting = self.state in (State.IDLE, State.WAITING)  # not HOLDING
        if not self.has_mission:
            self._go(State.IDLE, self.absent or "no mission", now)
            return
        if self.mission_finished:
            if resting:
                reason, severity = self._finished
                self._go(State.HOLDING, reason, now, severity=severity)
            return
        if not self.pose_fresh(now, pose_stamp_s):
            reason = "no pose" if pose_stamp_s is None else "pose stale or rejected"
            if self.state is State.WAITING:
                self._go(State.IDLE, reason, now)
            elif self.state is State.IDLE:
                self.reason = reason  # a detail of IDLE, not worth an announcement
            return
        resume = (self.state is State.HOLDING and self.stop_reason is not None
                  and self.stop_reason.resumable)
        self.stop_reason = None
        self._go(State.TRACKING, "pose fresh again" if resume else "engaged with a mission",
                 now, resume=resume)
