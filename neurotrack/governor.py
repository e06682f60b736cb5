"""Reference governor: the waypoint reference waits for a robot that falls behind.

A bare time-parameterised reference runs away from a robot that is blocked,
slipping or stopped; the tracking error then grows without bound and the
controller chases a point far down the path. The governor keeps its own
reference time tau and advances it at a rate r in [0, 1] (r = 1: the path's own
timing). The desired state is the path at tau with both velocities scaled by r,
``v = r vd(tau)``, ``w = r wd(tau)``, so (v, w) stay consistent with the path's
curvature.

r is steered by the along-track lead of the reference over the robot,
``lead = s_ref - s_robot`` (the robot projected onto the path near its last
projection):

    lead <= slow_lead_m            r -> 1        (normal tracking)
    slow_lead_m .. max_lead_m      r -> smoothstep down to 0
    any lead                       r vd <= sqrt(2 * 0.8 a_max * (max_lead - lead))

The last line is a braking curve: the reference can always stop by
``max_lead_m`` at 80% of the acceleration limit, so with the robot stopped it
comes to rest at ``max_lead_m`` (within a few millimetres of discretisation)
and holds there. It also caps the speed: a cruise above
:func:`reachable_speed_mps` (sqrt(1.6 a max_lead), less the rover's lag) is
never reached, so the daemon's configuration refuses one. Each step, r is
chosen so that the speed handed out, r vd,
differs from the previous one by at most ``max_accel_mps2 * dt``: no steps in
the reference speed, whatever the robot does. (The path's own profile already
keeps within that limit, so r = 1 reproduces the path's timing exactly.)

Progress. The robot's projection is searched only near the progress already
made: from ``window_m`` behind its last projection to ``window_m`` ahead, never
past the next waypoint it has not reached, and never back behind the last one it
has (less the arrival tolerance). Waypoints are reached in order and the count
never goes down: the next one is reached when the robot's projection comes
within ``arrival_tolerance_m`` of it along the path, or the robot itself within
``arrival_tolerance_m`` of its point on the path (so a rover that cuts a detour
of the path, such as the loop a path makes to reach a first waypoint a few mm
behind the rover, is not held at the detour). A projection held at the front
edge is at the next waypoint, which is then reached: the edge never stalls a
robot that is really there. This holds for every projection, each step, a
restart after a stop (:meth:`ReferenceGovernor.reset_from`) and the first one:
so a robot standing at the start of a closed path (a square that ends where it
starts) is at the start, not at the end, and a robot beside a later leg (a
lawnmower's next row, a hairpin's way back) stays on its own, whatever the pose
rate, drops or stalls. The path is :attr:`~ReferenceGovernor.done` only when
every waypoint has been reached in order, the robot's last pose is within
``arrival_tolerance_m`` of the last point or past the finish line through it
(the line across the path's heading there), and the reference has arrived there.
The finish line is ArduPilot's own rule for a waypoint overrun: the daemon does not
back a rover that faces along its path up to it (``service/control/tick.py``), so
a rover that overran the end is finished where it stands rather than left waiting
at v = 0.

Per-waypoint radii and holds. A path built with waypoint options carries an
acceptance radius per waypoint (``path.waypoint_accept_m``, the tolerance above
for that waypoint, the last one's for arrival) and a hold time per stop
(``path.waypoint_hold_s``). At a stop the reference comes to rest at the
waypoint (the path's speed is 0 there) and stays there: its time does not pass
the stop until the robot has reached the waypoint and then ``hold_s`` more
seconds of steps have gone by. So the hold is the robot's wait at the waypoint,
however late it arrives; a hold at the last waypoint delays :attr:`done`.
:attr:`holding_s` says how much of the current hold is left.
"""

from __future__ import annotations

import math

from neurotrack.geometry import DesiredState, Pose
from neurotrack.waypoints import WaypointPath

_BRAKE_SHARE = 0.8  # of max_accel used by the braking curve: headroom for the rate limit
# The lead a tracking rover keeps at cruise (its lag behind the reference), allowed for
# when checking that a cruise speed is reachable: seen on ArduPilot's SITL at 0.8 m/s,
# |e_d| <= 0.1 m on the straights (docs/ARDUPILOT.md, "The cruise speed").
TRACKING_LAG_M = 0.2


def reachable_speed_mps(max_accel_mps2: float, max_lead_m: float,
                        lag_m: float = TRACKING_LAG_M) -> float:
    """The fastest reference speed the braking curve allows with the rover ``lag_m``
    behind: sqrt(2 * 0.8 * max_accel * (max_lead - lag)) [m/s] (0 if max_lead <= lag).

    A cruise above it is never reached: the governor holds the reference to what
    can stop within ``max_lead_m`` of the rover.
    """
    return math.sqrt(2.0 * _BRAKE_SHARE * max_accel_mps2 * max(0.0, max_lead_m - lag_m))


def lead_needed_m(cruise_mps: float, max_accel_mps2: float,
                  lag_m: float = TRACKING_LAG_M) -> float:
    """The smallest ``max_lead_m`` whose braking curve lets ``cruise_mps`` through [m]."""
    return cruise_mps * cruise_mps / (2.0 * _BRAKE_SHARE * max_accel_mps2) + lag_m


def _smoothstep(x: float) -> float:
    """0 at x <= 0, 1 at x >= 1, C1-smooth between."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class ReferenceGovernor:
    """Advances a waypoint path's reference at a rate that waits for the robot.

    Args:
        path: the path to run along.
        max_lead_m: the reference never runs further than this ahead of the
            robot along the path [m] (> 0).
        slow_lead_m: lead at which slowing starts [m]; None = max_lead_m / 2.
            Must be in [0, max_lead_m).
        window_m: arc-length window for projecting the robot near its last
            projection [m] (keeps it on the right leg of a crossing path); the
            window never reaches past the next waypoint not yet reached.

    Raises:
        ValueError: naming the bad argument.
    """

    def __init__(
        self,
        path: WaypointPath,
        max_lead_m: float,
        slow_lead_m: float | None = None,
        window_m: float = 5.0,
    ) -> None:
        if not (math.isfinite(max_lead_m) and max_lead_m > 0.0):
            raise ValueError(f"max_lead_m must be finite and > 0, got {max_lead_m!r}")
        slow = 0.5 * max_lead_m if slow_lead_m is None else slow_lead_m
        if not (math.isfinite(slow) and 0.0 <= slow < max_lead_m):
            raise ValueError(
                f"slow_lead_m must be in [0, max_lead_m = {max_lead_m}), got {slow_lead_m!r}"
            )
        if not (math.isfinite(window_m) and window_m > 0.0):
            raise ValueError(f"window_m must be finite and > 0, got {window_m!r}")
        self.path = path
        self.max_lead_m = max_lead_m
        self.slow_lead_m = slow
        self.window_m = window_m
        self._tau_s = 0.0
        self._rate = 1.0
        self._robot_s: float | None = None
        self._robot_xy = (math.nan, math.nan)
        self._reached = 1  # path points reached (the first is where the path starts)
        self._next_xy = self._point_xy(1)  # where the next one to reach is
        self._timing_at: tuple[float, tuple[float, float, float]] | None = None
        self.time_s = 0.0
        # Stops with a hold, in order: (point index, path time of the stop, hold [s]).
        # (At most the path's duration: the last point's time, recomputed, may round above it.)
        self._holds = [(i, min(path.time_at_s(path.waypoint_s[i]), path.duration_s), h)
                       for i, h in enumerate(path.waypoint_hold_s) if h > 0.0]
        self._hold = 0  # the next hold not yet served
        self._held_s = 0.0  # how much of it has been served

    # ------------------------------------------------------------- state --

    @property
    def tau_s(self) -> float:
        """The governor's reference time: where on the path's timeline it is [s]."""
        return self._tau_s

    @property
    def rate(self) -> float:
        """Current time-scaling rate r in [0, 1] (1 = the path's own timing)."""
        return self._rate

    @property
    def s_m(self) -> float:
        """Arc length of the reference point [m]."""
        return self._timing()[0]

    @property
    def robot_s_m(self) -> float:
        """Arc length of the robot's last projection onto the path [m] (0 before any)."""
        return 0.0 if self._robot_s is None else self._robot_s

    @property
    def reached(self) -> int:
        """How many of the path's points the robot has reached, in order (never decreases).

        The first point (where the path starts) counts as reached; all of them
        (``len(path.waypoint_s)``) once the robot's projection is within
        ``arrival_tolerance_m`` of the end.
        """
        return self._reached

    @property
    def holding_s(self) -> float | None:
        """Time left of the hold at the stop the reference is resting at [s]; None if it
        is not resting at a stop (still driving to it, or past every hold)."""
        if self._hold >= len(self._holds):
            return None
        _, t_stop, hold_s = self._holds[self._hold]
        if self._tau_s < t_stop:
            return None
        return max(hold_s - self._held_s, 0.0)

    @property
    def waiting_for_robot(self) -> bool:
        """The reference rests at a stop the robot has not reached yet."""
        if self._hold >= len(self._holds):
            return False
        index, t_stop, _ = self._holds[self._hold]
        return self._tau_s >= t_stop and self._reached <= index

    def speed_ahead_mps(self, ahead_s: float) -> float:
        """The speed the reference will hand out ``ahead_s`` [s] of path time on, at
        the rate in force, not beyond the next stop (where it is 0) [m/s]."""
        end = self.path.duration_s
        if self._hold < len(self._holds):
            end = min(end, self._holds[self._hold][1])
        t = min(self._tau_s + self._rate * ahead_s, end)
        return self._rate * self.path.timing(t)[1]

    @property
    def lead_m(self) -> float:
        """Along-track lead of the reference over the robot [m]."""
        return self.s_m - self.robot_s_m

    @property
    def progress(self) -> float:
        """Fraction of the path the robot has covered, 0..1 (1 once ``done``)."""
        if self.done:
            return 1.0
        return min(max(self.robot_s_m / self.path.length_m, 0.0), 1.0)

    @property
    def done(self) -> bool:
        """The robot has arrived: every waypoint reached in order, its last pose within
        arrival tolerance of the last point or past the finish line through it, and
        the reference at the end."""
        if self._tau_s < self.path.duration_s or self._reached < len(self.path.waypoint_s):
            return False
        if self._hold < len(self._holds):
            return False  # a hold at the last waypoint is still being served
        end = self.path.end_pose
        dx, dy = self._robot_xy[0] - end.x, self._robot_xy[1] - end.y
        if math.hypot(dx, dy) <= self.path.waypoint_accept_m[-1]:
            return True
        return dx * math.cos(end.theta) + dy * math.sin(end.theta) >= 0.0  # the finish line

    # ----------------------------------------------------------- control --

    def advance(self, dt: float, robot: Pose) -> DesiredState:
        """Move the reference on by ``dt`` [s] given the robot's pose; returns Xd.

        Raises:
            ValueError: if ``dt`` is not finite and >= 0 or the pose is not finite.
        """
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
        if not robot.is_finite():
            raise ValueError(f"robot pose must be finite, got {robot}")
        self._project(robot)
        v_prev = self._rate * self._timing()[1]  # the speed last handed out
        # Over this step the reference moves at the rate in force; then the rate for
        # the new point is chosen so the handed-out speed steps by <= max_accel * dt.
        self._tau_s = self._hold_at_stop(min(self._tau_s + self._rate * dt,
                                             self.path.duration_s), dt)
        s_ref, v_path, _ = self._timing()
        self._rate = self._next_rate(dt, s_ref - self.robot_s_m, v_path, v_prev)
        self.time_s += dt
        return self.desired()

    def desired(self) -> DesiredState:
        """The current desired state (path at tau, velocities scaled by r)."""
        s, v_path, _ = self._timing()
        x, y, theta, kappa = self.path.geometry_at_s(s)  # one evaluation, not two
        v = self._rate * v_path
        return DesiredState(x, y, theta, v, v * kappa)

    def reset_from(self, robot: Pose) -> DesiredState:
        """Restart from rest at the robot's projection near its progress (after a stop).

        The projection is searched as in every step (see the module docstring): near
        the progress already made, never past a waypoint not yet reached. The rate
        restarts at 0 and ramps up within the acceleration limit.
        """
        if not robot.is_finite():
            raise ValueError(f"robot pose must be finite, got {robot}")
        self._project(robot)
        self._tau_s = self.path.time_at_s(self.robot_s_m)
        self._rate = 0.0
        return self.desired()

    def start_at(self, robot: Pose) -> DesiredState:
        """Start at the robot's projection near the path's start, at the path's timing
        (rate 1): a takeover path built while the robot drove on past its start.
        """
        if not robot.is_finite():
            raise ValueError(f"robot pose must be finite, got {robot}")
        self._robot_s, self._reached, self._next_xy = None, 1, self._point_xy(1)  # at the start
        self._hold, self._held_s = 0, 0.0
        self._project(robot)
        self._tau_s = self.path.time_at_s(self.robot_s_m)
        self._rate = 1.0
        return self.desired()

    def _hold_at_stop(self, tau_s: float, dt: float) -> float:
        """``tau_s``, held at the next stop until the robot has reached it and its hold
        is served (``dt`` of it served in this step, once the robot is there)."""
        if self._hold >= len(self._holds):
            return tau_s
        index, t_stop, hold_s = self._holds[self._hold]
        if tau_s < t_stop:
            return tau_s
        if self._reached > index:
            if self._held_s >= hold_s:  # served: go on from the stop
                self._hold, self._held_s = self._hold + 1, 0.0
                return self._hold_at_stop(tau_s, dt)
            self._held_s += dt
        return t_stop

    def _project(self, robot: Pose) -> None:
        """Project the robot onto the window near its progress; count waypoints reached."""
        ws = self.path.waypoint_s
        accept = self.path.waypoint_accept_m
        s_prev = self.robot_s_m
        s_next_wp = ws[self._reached] if self._reached < len(ws) else self.path.length_m
        hi = min(s_prev + self.window_m, s_next_wp)
        lo = min(max(s_prev - self.window_m, ws[self._reached - 1] - accept[self._reached - 1]),
                 hi)
        s = self.path.project_within(robot.x, robot.y, lo, hi, s_prev)
        self._robot_s = s
        self._robot_xy = (robot.x, robot.y)
        reached = self._reached
        while reached < len(ws) and ws[reached] <= s + accept[reached]:  # along the path
            reached += 1
        while reached < len(ws):  # or by the robot's own position, next one first
            x, y = self._next_xy if reached == self._reached else self._point_xy(reached)
            if math.hypot(robot.x - x, robot.y - y) > accept[reached]:
                break
            reached += 1
        if reached != self._reached:
            self._reached = reached
            self._next_xy = self._point_xy(reached)

    def _point_xy(self, index: int) -> tuple[float, float]:
        """The path's point at its ``index``-th waypoint (its end past the last)."""
        ws = self.path.waypoint_s
        x, y, _, _ = self.path.geometry_at_s(ws[min(index, len(ws) - 1)])
        return x, y

    def _timing(self) -> tuple[float, float, float]:
        """``path.timing(tau)``, remembered for the last tau (a tick asks up to 3 times)."""
        cached = self._timing_at
        if cached is not None and cached[0] == self._tau_s:
            return cached[1]
        result = self.path.timing(self._tau_s)
        self._timing_at = (self._tau_s, result)
        return result

    def _next_rate(self, dt: float, lead_m: float, v_path: float, v_prev: float) -> float:
        """Rate r at the new point: towards the lead-based target, speed step <= a dt."""
        limits = self.path.limits
        span = self.max_lead_m - self.slow_lead_m
        target = 1.0 - _smoothstep((lead_m - self.slow_lead_m) / span)
        if v_path <= 1e-9:
            return target  # the path is at rest here: any rate hands out v = 0
        brake_speed = math.sqrt(
            2.0 * _BRAKE_SHARE * limits.max_accel_mps2 * max(0.0, self.max_lead_m - lead_m)
        )
        wanted = min(target * v_path, brake_speed)
        step = limits.max_accel_mps2 * dt * (1.0 + 1e-9)  # the path's own steps pass
        v_next = min(max(wanted, v_prev - step), v_prev + step)
        return min(max(v_next / v_path, 0.0), 1.0)
