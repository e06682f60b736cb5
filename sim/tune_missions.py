"""The missions ``neurotrack tune`` sweeps over, built for a cruise speed and a rover.

* ``line``: a straight line at the cruise speed; nominal start 1 m to its right.
* ``circle``: a circle at the cruise speed, radius max(2 m, 2 v / max yaw rate) (so
  the path uses at most half the rover's yaw rate); nominal start 0.6 m inside it.
* ``square``: an 8 m waypoint square (``neurotrack.waypoints``) timed like the
  daemon's missions (cruise speed, path accelerations within half the rover's,
  corner radius for that speed, the path's start ramp); nominal start at its first
  point, heading along the first leg.
* ``paper_circle``: the paper's circle (x^2 + y^2 = 1, vd = wd = 1, desired start
  (1, 0, pi/2)) from its robot start (0, -0.6, 0); ignores the cruise speed.

Every mission lasts long enough to settle: 20 s (line, circle, paper_circle) or the
path's duration plus 5 s (square).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from neurotrack.geometry import Pose
from neurotrack.reference import CircleReference, LineReference
from neurotrack.rover import RoverLimits
from neurotrack.tuning import Mission
from neurotrack.waypoints import PathLimits, WaypointPath

SETTLE_RUN_S = 20.0
SQUARE_SIDE_M = 8.0


def _line(speed: float, limits: RoverLimits, start_tau_s: float) -> Mission:
    ref = LineReference(Pose(0.0, 0.0, 0.0), speed)
    return Mission("line", ref, Pose(0.0, -1.0, 0.0), SETTLE_RUN_S, speed)


def _circle(speed: float, limits: RoverLimits, start_tau_s: float) -> Mission:
    radius = max(2.0, 2.0 * speed / limits.max_yaw_rate_rad_s)
    ref = CircleReference((0.0, 0.0), radius, speed, 0.0, "ccw")
    start = Pose(radius - 0.6, 0.0, 0.5 * math.pi)
    return Mission("circle", ref, start, SETTLE_RUN_S, speed)


def _square(speed: float, limits: RoverLimits, start_tau_s: float) -> Mission:
    side = SQUARE_SIDE_M
    path_limits = PathLimits(
        cruise_speed_mps=speed, max_accel_mps2=min(0.5, 0.5 * limits.max_accel_mps2),
        max_lateral_accel_mps2=0.5, max_yaw_rate_rad_s=min(0.8, 0.5 * limits.max_yaw_rate_rad_s),
        start_tau_s=start_tau_s)
    ref = WaypointPath.build([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side], [0.0, 0.0]],
                             path_limits)
    return Mission("square", ref, Pose(0.0, 0.0, 0.0), ref.duration_s + 5.0, speed)


def _paper_circle(speed: float, limits: RoverLimits, start_tau_s: float) -> Mission:
    ref = CircleReference((0.0, 0.0), 1.0, 1.0, 0.0, "ccw")
    return Mission("paper_circle", ref, Pose(0.0, -0.6, 0.0), SETTLE_RUN_S, 1.0)


MISSIONS: dict[str, Callable[[float, RoverLimits, float], Mission]] = {
    "line": _line, "circle": _circle, "square": _square, "paper_circle": _paper_circle,
}


def build_missions(names: list[str], speed_mps: float, limits: RoverLimits,
                   start_tau_s: float) -> tuple[Mission, ...]:
    """The named missions for this cruise speed [m/s] and rover.

    Raises:
        ValueError: an unknown name (lists the valid ones) or a path that cannot be built.
    """
    unknown = [n for n in names if n not in MISSIONS]
    if unknown:
        raise ValueError(f"unknown mission(s) {', '.join(unknown)}; valid: {', '.join(MISSIONS)}")
    return tuple(MISSIONS[n](speed_mps, limits, start_tau_s) for n in names)
