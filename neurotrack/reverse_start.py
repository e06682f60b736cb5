"""A car's start with its first leg behind it: back up along an arc, then drive on.

A car turns forward at its radius R at the least. With its first leg more than 100
degrees off its heading, a forward start must loop out ahead of the rover and come
back (``neurotrack.path_geometry``, the loop start): on ArduPilot's SITL car that loop
alone is 0.61 m RMS from the legs of a 20 m square whose first leg is straight behind
(docs/ARDUPILOT.md, "The start"). Backing up first turns the car most of the way
round within about R of where it stood, as a driver's three-point turn does:

* reversing along an arc of radius R, its heading turns by ``|delta| - 90`` degrees
  (``delta`` the angle from its heading to the leg, the turn going that way), so it
  ends R (1 - cos) off the leg, facing it at a right angle;
* from there the forward path from rest rejoins the leg with one corner.

The arc is planned here as a motion: a rest-to-rest trapezoidal speed profile along
the arc (at most ``speed_mps``, accelerating and braking at ``accel_mps2``). Its
desired states are those of the *virtual* rover that drives the arc forwards: its
heading is the real one plus pi, its speed the real speed negated, its yaw rate the
real one. A tracker for forward motion tracks it unchanged; the caller flips the
pose in and the speed out (``service/control/tick.py``). Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from neurotrack.geometry import DesiredState, Pose, wrap_angle
from neurotrack.path_geometry import START_BEHIND_RAD

#: A start this far off the first leg or more backs up first [rad]: where the forward
#: start would loop round (``neurotrack.path_geometry``).
REVERSE_ABOVE_RAD = START_BEHIND_RAD


@dataclass(frozen=True, slots=True)
class ReverseArc:
    """Backing up along a circular arc, rest to rest.

    Attributes:
        x0, y0: where it starts (ENU) [m].
        psi0: the direction of motion at the start [rad]: the rover's heading + pi.
        curvature: signed curvature of the arc in the direction of motion [1/m]
            (> 0: the heading turns counter-clockwise).
        length_m: arc length [m], > 0.
        speed_mps: top speed of the profile [m/s], > 0.
        accel_mps2: its acceleration and braking [m/s^2], > 0.
    """

    x0: float
    y0: float
    psi0: float
    curvature: float
    length_m: float
    speed_mps: float
    accel_mps2: float

    def __post_init__(self) -> None:
        for name in ("x0", "y0", "psi0", "curvature"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"reverse arc {name} must be finite, got {getattr(self, name)}")
        for name in ("length_m", "speed_mps", "accel_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"reverse arc {name} must be a finite number > 0, got {value}")

    @property
    def _top_mps(self) -> float:
        """The profile's peak: the top speed, or lower on an arc too short to reach it."""
        return min(self.speed_mps, math.sqrt(self.accel_mps2 * self.length_m))

    @property
    def duration_s(self) -> float:
        """How long the profile lasts [s]."""
        top, a = self._top_mps, self.accel_mps2
        return 2.0 * top / a + max(self.length_m - top * top / a, 0.0) / top

    def _distance_speed_accel(self, t_s: float) -> tuple[float, float, float]:
        """(distance along the arc [m], speed >= 0 [m/s], d speed / dt [m/s^2]) at ``t_s``."""
        top, a, length = self._top_mps, self.accel_mps2, self.length_m
        t_ramp = top / a
        t_end = self.duration_s
        t = min(max(t_s, 0.0), t_end)
        if t < t_ramp:
            return 0.5 * a * t * t, a * t, a
        if t < t_end - t_ramp:
            return 0.5 * a * t_ramp * t_ramp + top * (t - t_ramp), top, 0.0
        left = t_end - t
        return length - 0.5 * a * left * left, a * left, -a if left > 0.0 else 0.0

    def point_at(self, s_m: float) -> tuple[float, float, float]:
        """(x, y, direction of motion) at ``s_m`` along the arc [m, m, rad]."""
        k, psi0 = self.curvature, self.psi0
        psi = psi0 + k * s_m
        if abs(k) < 1e-12:
            return self.x0 + s_m * math.cos(psi0), self.y0 + s_m * math.sin(psi0), psi
        return (self.x0 + (math.sin(psi) - math.sin(psi0)) / k,
                self.y0 - (math.cos(psi) - math.cos(psi0)) / k, wrap_angle(psi))

    def desired_at(self, t_s: float) -> tuple[DesiredState, float]:
        """The virtual (forward-driving) rover's desired state at ``t_s`` after the start,
        and its acceleration [m/s^2]; after the end, at rest at the end."""
        s, v, accel = self._distance_speed_accel(t_s)
        x, y, psi = self.point_at(s)
        return DesiredState(x, y, psi, v, self.curvature * v), accel

    @property
    def end_pose(self) -> Pose:
        """The rover's pose at the end (its real heading)."""
        x, y, psi = self.point_at(self.length_m)
        return Pose(x, y, wrap_angle(psi + math.pi))


def plan_reverse_start(pose: Pose, target: tuple[float, float], radius_m: float,
                       speed_mps: float, accel_mps2: float) -> ReverseArc | None:
    """The arc to back up along before driving to ``target``, or None if none is needed.

    None unless ``target`` is at least :data:`REVERSE_ABOVE_RAD` off the rover's heading
    and at least three radii away (closer, the car would back up past it). The arc
    turns the heading by ``|delta| - 90`` degrees towards ``target``'s bearing.

    Raises:
        ValueError: a non-finite pose or target, or a radius, speed or acceleration
            that is not a finite number > 0.
    """
    if not (pose.is_finite() and math.isfinite(target[0]) and math.isfinite(target[1])):
        raise ValueError(f"reverse start needs a finite pose and target, got {pose}, {target}")
    for name, value in (("radius_m", radius_m), ("speed_mps", speed_mps),
                        ("accel_mps2", accel_mps2)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"reverse start {name} must be a finite number > 0, got {value}")
    dx, dy = target[0] - pose.x, target[1] - pose.y
    if math.hypot(dx, dy) < 3.0 * radius_m:
        return None
    delta = wrap_angle(math.atan2(dy, dx) - pose.theta)
    if abs(delta) < REVERSE_ABOVE_RAD:
        return None
    turn = abs(delta) - 0.5 * math.pi
    side = 1.0 if delta > 0.0 else -1.0
    return ReverseArc(pose.x, pose.y, wrap_angle(pose.theta + math.pi), side / radius_m,
                      radius_m * turn, speed_mps, accel_mps2)
