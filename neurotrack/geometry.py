"""Poses, commands and the tracking error of the paper's eq 3, in the ENU frame.

Every heading in the project goes through :func:`wrap_angle`. The value types
here are plain frozen dataclasses without validation, because they sit on the
control hot path; the edges that create them from outside data (transports,
config and scenario loaders) check finiteness, and the controllers reject
non-finite inputs themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi].

    Args:
        angle_rad: any finite angle [rad].

    Returns:
        The equivalent angle in (-pi, pi] [rad]. Non-finite input is returned
        unchanged (NaN stays NaN), so callers' finiteness checks still see it.
    """
    wrapped = math.remainder(angle_rad, _TWO_PI)  # in [-pi, pi], exact
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True, slots=True)
class Pose:
    """A planar robot pose in ENU.

    Attributes:
        x: east [m].
        y: north [m].
        theta: heading [rad], counter-clockwise from +x (east).
    """

    x: float
    y: float
    theta: float

    def is_finite(self) -> bool:
        """True if every component is a finite number."""
        return math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.theta)


@dataclass(frozen=True, slots=True)
class DesiredState:
    """The desired robot state Xd of eq 5: a pose and its velocities.

    Attributes:
        x: desired east position [m].
        y: desired north position [m].
        theta: desired heading [rad] (ENU, CCW from east).
        v: desired forward speed vd [m/s].
        w: desired yaw rate wd [rad/s], positive = counter-clockwise (left).
    """

    x: float
    y: float
    theta: float
    v: float
    w: float

    @property
    def pose(self) -> Pose:
        """The desired pose Pd."""
        return Pose(self.x, self.y, self.theta)


@dataclass(frozen=True, slots=True)
class Command:
    """A velocity command (vc, wc).

    Attributes:
        v: forward speed [m/s], positive = forward.
        w: yaw rate [rad/s], positive = counter-clockwise (left turn).
    """

    v: float
    w: float

    def is_finite(self) -> bool:
        """True if both components are finite."""
        return math.isfinite(self.v) and math.isfinite(self.w)


# Every tracker builds a Command each control step. The __init__ that
# dataclass(frozen=True) writes sets each field through object.__setattr__, which
# took ~15 % of a whole neural step (benchmarks/bench_controller.py); this one sets
# the two slots through their descriptors. Same signature and result, and the
# instance stays frozen: Command.__setattr__ still raises FrozenInstanceError.
_set_v = vars(Command)["v"].__set__
_set_w = vars(Command)["w"].__set__


def _command_init(self: Command, v: float, w: float) -> None:
    _set_v(self, v)
    _set_w(self, w)


setattr(Command, "__init__", _command_init)  # noqa: B010 (mypy: no method assignment)

STOP = Command(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class TrackingError:
    """The tracking error Ep of eq 3, in the robot frame.

    Attributes:
        e_d: error along the driving direction [m] (positive = target ahead).
        e_l: lateral error [m] (positive = target to the left).
        e_theta: heading error thd - thc wrapped to (-pi, pi] [rad].
    """

    e_d: float
    e_l: float
    e_theta: float


def tracking_error_xy(
    xc: float, yc: float, thc: float, xd: float, yd: float, thd: float
) -> tuple[float, float, float]:
    """Eq 3 on bare floats (the hot path): returns (e_d [m], e_l [m], e_theta [rad])."""
    dx = xd - xc
    dy = yd - yc
    c = math.cos(thc)
    s = math.sin(thc)
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(thd - thc)


def tracking_error(robot: Pose, desired: Pose | DesiredState) -> TrackingError:
    """World-to-robot tracking error of eq 3.

    Args:
        robot: current pose Pc (ENU).
        desired: desired pose Pd (ENU); a DesiredState is accepted for its pose.

    Returns:
        The error (e_d, e_l, e_theta) in the robot's driving/lateral frame.
    """
    e_d, e_l, e_th = tracking_error_xy(
        robot.x, robot.y, robot.theta, desired.x, desired.y, desired.theta
    )
    return TrackingError(e_d, e_l, e_th)
