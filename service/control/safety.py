"""The safety state machine: when the daemon may move the rover, and how it stops.

A plain class fed events (poses, vehicle status, mission changes) and time; no
asyncio, no I/O. The control loop asks it once per tick what to do::

                 engaged, mission, fresh pose
     +--------+ ---------------------------------> +----------+  new mission while
     |  IDLE  |                                    | TRACKING |  tracking: takes over
     +--------+                                    +----------+  without a jump
       ^    ^                                        |      ^
       |    |        stale or rejected pose,         |      |  fresh pose again
       |    |        mission done, cross-track       |      |  (resume from rest,
       |    |        abort, mission cleared          v      |  tracker reset), or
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
       +-- not engaged (left GUIDED, disarmed, vehicle silent): from every
           state, zero at once; never re-engaged unless link.auto_engage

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
* ``abort_distance_m``: further than this from the path, tracking is not
  recovering but failing; stop and report rather than chase.

Leaving GUIDED (or disarming) drops to IDLE at once, with zero commands; the
daemon never re-engages on its own unless ``link.auto_engage`` says so.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from neurotrack.geometry import STOP, Command, Pose

from ..transports.base import PoseSample, VehicleStatus

_ZERO_EPS = 1e-6


class State(enum.IntEnum):
    """Safety states; the values are the NT_STATE telemetry numbers."""

    IDLE = 0
    TRACKING = 1
    STOPPING = 2
    HOLDING = 3


class StopReason(enum.Enum):
    """Why the rover is stopping or holding; ``resumable`` ones resume by themselves."""

    STALE_POSE = "pose stale or rejected"
    MISSION_DONE = "mission complete"
    CROSS_TRACK = "cross-track error beyond abort distance"
    MISSION_CLEARED = "mission cleared"
    CONTROLLER_FAULT = "controller fault"
    SHUTDOWN = "shutting down"

    @property
    def resumable(self) -> bool:
        """True if the stop ends by itself when the cause goes away."""
        return self is StopReason.STALE_POSE


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """Limits of the state machine (see the module docstring for why).

    Attributes:
        pose_timeout_s: a pose older than this is stale [s].
        max_pose_jump_m: largest plausible jump between samples beyond motion [m].
        max_speed_mps: the rover's top speed, for the motion allowance [m/s].
        reanchor_after_s: accept a new anchor after this long without a good pose [s].
        vehicle_timeout_s: vehicle status older than this means disengaged [s].
        abort_distance_m: cross-track error that aborts the mission [m].
        decel_mps2: deceleration while stopping [m/s^2].
        yaw_decel_rad_s2: yaw-rate deceleration while stopping [rad/s^2].
    """

    pose_timeout_s: float = 0.3
    max_pose_jump_m: float = 1.0
    max_speed_mps: float = 1.0
    reanchor_after_s: float = 3.0
    vehicle_timeout_s: float = 3.0
    abort_distance_m: float = 3.0
    decel_mps2: float = 1.0
    yaw_decel_rad_s2: float = 3.0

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
    """

    old: State
    new: State
    reason: str
    stamp_s: float
    resume: bool = False


def _toward_zero(value: float, step: float) -> float:
    return 0.0 if abs(value) <= step else value - math.copysign(step, value)


class SafetyMonitor:
    """The state machine of the module docstring.

    Feed it :meth:`on_pose`, :meth:`on_vehicle`, :meth:`on_mission`; each tick call
    :meth:`update` (state changes that depend on time), then, while TRACKING,
    :meth:`mission_done` / :meth:`check_cross_track`; finally :meth:`command`
    turns the tracker's command (or none) into the one to send.
    """

    def __init__(self, params: SafetyParams) -> None:
        self.params = params
        self.state = State.IDLE
        self.reason: str | None = "no mission"
        self.stop_reason: StopReason | None = None
        self.rejected_poses = 0
        self.last_rejection: str | None = None
        self.pose: PoseSample | None = None
        self.vehicle: VehicleStatus | None = None
        self.has_mission = False
        self.mission_finished = False
        self._last_command = STOP
        self._transitions: list[Transition] = []

    # ----------------------------------------------------------------- events

    def on_pose(self, sample: PoseSample) -> bool:
        """Validate a pose sample; returns True if accepted (else counted as rejected)."""
        reason = self._implausible(sample)
        if reason is not None:
            self.rejected_poses += 1
            self.last_rejection = reason
            return False
        self.pose = sample
        return True

    def _implausible(self, sample: PoseSample) -> str | None:
        pose = sample.pose
        if not (pose.is_finite() and math.isfinite(sample.stamp_s)):
            return f"non-finite pose {pose}"
        last = self.pose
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

    def on_vehicle(self, status: VehicleStatus) -> None:
        """Record the vehicle's mode and armed state."""
        self.vehicle = status

    def on_mission(self, has_mission: bool) -> None:
        """A new mission (True) or a cleared one (False) was loaded."""
        self.has_mission = has_mission
        self.mission_finished = False

    # ----------------------------------------------------------------- queries

    def pose_age_s(self, now: float) -> float | None:
        """Age of the last accepted pose [s], or None if there is none."""
        return None if self.pose is None else now - self.pose.stamp_s

    def pose_fresh(self, now: float) -> bool:
        """True if the last accepted pose is younger than pose_timeout_s."""
        age = self.pose_age_s(now)
        return age is not None and age <= self.params.pose_timeout_s

    def disengaged_reason(self, now: float) -> str | None:
        """Why setpoints would not move the rover now (None if engaged)."""
        status = self.vehicle
        if status is None:
            return "no vehicle status yet"
        if now - status.stamp_s > self.params.vehicle_timeout_s:
            return f"vehicle silent for {now - status.stamp_s:.1f} s"
        if not status.guided:
            return f"vehicle in {status.mode_name}, not GUIDED"
        if not status.armed:
            return "vehicle disarmed"
        return None

    def drain_transitions(self) -> list[Transition]:
        """The state changes since the last call (oldest first)."""
        out, self._transitions = self._transitions, []
        return out

    # ----------------------------------------------------------------- transitions

    def _go(self, new: State, reason: str, now: float, resume: bool = False) -> None:
        if new is self.state and reason == self.reason:
            return
        self._transitions.append(Transition(self.state, new, reason, now, resume))
        self.state = new
        self.reason = reason if new is not State.TRACKING else None

    def stop(self, reason: StopReason, now: float) -> None:
        """Begin a controlled stop (from TRACKING); other states ignore it."""
        if self.state is State.TRACKING:
            self.stop_reason = reason
            if reason in (StopReason.MISSION_DONE, StopReason.CROSS_TRACK):
                self.mission_finished = True
            self._go(State.STOPPING, reason.value, now)

    def mission_done(self, now: float) -> None:
        """The reference reached the last waypoint: stop there."""
        self.stop(StopReason.MISSION_DONE, now)

    def check_cross_track(self, cross_track_m: float, now: float) -> None:
        """Abort when the rover is further from the path than abort_distance_m."""
        if cross_track_m > self.params.abort_distance_m or not math.isfinite(cross_track_m):
            self.stop(StopReason.CROSS_TRACK, now)
            self.reason = (f"{StopReason.CROSS_TRACK.value}: {cross_track_m:.2f} m > "
                           f"{self.params.abort_distance_m:g} m")

    def update(self, now: float) -> State:
        """Apply the time- and event-driven arrows; returns the state for this tick."""
        off = self.disengaged_reason(now)
        if off is not None:
            self._go(State.IDLE, off, now)
            self._last_command = STOP
            return self.state
        if self.state is State.TRACKING:
            self._update_tracking(now)
        if self.state is State.STOPPING and self._last_command == STOP:
            self._go(State.HOLDING, self.reason or "stopped", now)
            return self.state  # at least one tick of HOLDING before anything else
        if self.state in (State.IDLE, State.HOLDING):
            self._update_at_rest(now)
        return self.state

    def _update_tracking(self, now: float) -> None:
        if not self.has_mission:
            self.stop(StopReason.MISSION_CLEARED, now)
        elif not self.pose_fresh(now):
            self.stop(StopReason.STALE_POSE, now)
            if self.last_rejection is not None:
                self.reason = f"{StopReason.STALE_POSE.value}: {self.last_rejection}"

    def _update_at_rest(self, now: float) -> None:
        if not self.has_mission:
            self._go(State.IDLE, "no mission", now)
            return
        if self.mission_finished:
            if self.state is State.IDLE:
                self._go(State.HOLDING, self.reason or "mission finished", now)
            return
        if not self.pose_fresh(now):
            reason = "no pose" if self.pose is None else "pose stale or rejected"
            if self.state is State.IDLE:
                self.reason = reason
            return
        resume = self.state is State.HOLDING and self.stop_reason is StopReason.STALE_POSE
        self.stop_reason = None
        self.last_rejection = None
        self._go(State.TRACKING, "pose fresh again" if resume else "engaged with a mission",
                 now, resume=resume)

    # ----------------------------------------------------------------- output

    def command(self, tracker_command: Command | None, dt_s: float) -> Command:
        """The command for this tick, given the state (call after :meth:`update`).

        Args:
            tracker_command: the tracker's output while TRACKING (None otherwise).
            dt_s: the tick's control period [s], for the stopping ramp.

        Returns:
            TRACKING: the tracker's command; STOPPING: the last command ramped toward
            zero at the deceleration limits; IDLE, HOLDING: zero.
        """
        if self.state is State.TRACKING and tracker_command is not None:
            cmd = tracker_command
        elif self.state is State.STOPPING:
            last = self._last_command
            cmd = Command(_toward_zero(last.v, self.params.decel_mps2 * dt_s),
                          _toward_zero(last.w, self.params.yaw_decel_rad_s2 * dt_s))
            if abs(cmd.v) < _ZERO_EPS and abs(cmd.w) < _ZERO_EPS:
                cmd = STOP
        else:
            cmd = STOP
        self._last_command = cmd
        return cmd

    def record_sent(self, cmd: Command) -> None:
        """Tell the ramp what was actually sent after the final clamp."""
        self._last_command = cmd

    @property
    def last_command(self) -> Command:
        """The last command handed out [m/s, rad/s]."""
        return self._last_command

    @property
    def last_pose(self) -> Pose | None:
        """The last accepted pose."""
        return None if self.pose is None else self.pose.pose
