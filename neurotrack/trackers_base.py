"""What every tracker shares: the ``Tracker`` interface, input checks, eq 3, the ramp.

The checks raise ValueError naming the bad gain or input; a step that raises leaves
its tracker's state unchanged (the trackers check before they store). The start-up
ramp r(t) = 1 - exp(-t/tau) scales the desired velocities of all three kinds (see
:mod:`neurotrack.controllers` for why it scales both vd and wd).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import fields
from math import cos as _cos
from math import isfinite as _isfinite
from math import remainder as _remainder
from math import sin as _sin
from typing import Protocol

from neurotrack.geometry import Command, DesiredState, Pose

TWO_PI = 2.0 * math.pi


class Tracker(Protocol):
    """What the daemon and the closed-loop runner drive."""

    name: str

    def step(self, robot: Pose, desired: DesiredState, dt: float) -> Command:
        """One control period: the command to hold for the next ``dt`` [s]."""
        ...

    def reset(self) -> None:
        """Restart from rest (neuron state 0, ramp time 0)."""
        ...


class GainError(ValueError):
    """One gain out of its range, as data, so a config loader can key the report by gain.

    Attributes:
        gain: the gain's name (``k2``).
        problem: what is wrong with it (``must be > 0, got -1``).
        context: what the message is prefixed with (``tracker 'neural': ``), or "".
    """

    def __init__(self, gain: str, problem: str, context: str = "") -> None:
        super().__init__(f"{context}gain {gain} {problem}")
        self.gain = gain
        self.problem = problem
        self.context = context


def check_gain(name: str, value: object, *, positive: bool) -> None:
    """Raise GainError (a ValueError) unless ``value`` is a finite real number, > 0 or >= 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise GainError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise GainError(name, f"must be finite, got {value!r}")
    if positive and value <= 0.0:
        raise GainError(name, f"must be > 0, got {value!r}")
    if value < 0.0:
        raise GainError(name, f"must be >= 0, got {value!r}")


def gains_as_floats(params: object) -> None:
    """Store validated gains as Python floats (ints, numpy scalars in; fast floats out)."""
    for f in fields(params):  # type: ignore[arg-type]
        object.__setattr__(params, f.name, float(getattr(params, f.name)))


def check_step_inputs(
    e_d: float, e_l: float, e_th: float, vd: float, wd: float, dt: float
) -> None:
    """Raise ValueError naming the first bad input (the fast path is one test)."""
    # x * 0.0 is 0 for finite x and NaN for inf/NaN, and this sum cannot overflow.
    probe = e_d * 0.0 + e_l * 0.0 + e_th * 0.0 + vd * 0.0 + wd * 0.0 + dt * 0.0
    if probe == 0.0 and dt > 0.0 and vd >= 0.0:
        return
    named = {"e_d": e_d, "e_l": e_l, "e_theta": e_th, "desired v": vd, "desired w": wd, "dt": dt}
    for key, value in named.items():
        if not math.isfinite(value):
            raise ValueError(f"{key} must be finite, got {value!r}")
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    raise ValueError(f"desired v must be >= 0 m/s (reverse is outside the proof), got {vd!r}")


def check_poses(robot: Pose, desired: DesiredState) -> None:
    """Raise ValueError naming the first non-finite pose component."""
    probe = (robot.x * 0.0 + robot.y * 0.0 + robot.theta * 0.0
             + desired.x * 0.0 + desired.y * 0.0 + desired.theta * 0.0)
    if probe == 0.0:
        return
    for key, value in (("robot.x", robot.x), ("robot.y", robot.y), ("robot.theta", robot.theta),
                       ("desired.x", desired.x), ("desired.y", desired.y),
                       ("desired.theta", desired.theta)):
        if not math.isfinite(value):
            raise ValueError(f"{key} must be finite, got {value!r}")


def pose_error(robot: Pose, desired: DesiredState) -> tuple[float, float, float]:
    """Eq 3 on the poses, checked for non-finite input and overflow (the trackers' hot path).

    Returns:
        (e_d [m], e_l [m], e_theta [rad] in (-pi, pi]).

    Raises:
        ValueError: naming a non-finite pose component, or if the poses are so far
            apart (~1e308 m) that the error overflows.
    """
    thc = robot.theta
    dx = desired.x - robot.x
    dy = desired.y - robot.y
    d_th = desired.theta - thc
    # One test per stage on the fast path. A sum that is not finite is a bad input
    # (check_poses names it) or finite inputs so large that the sum overflows (go on).
    if not _isfinite(dx + dy + d_th + thc):
        check_poses(robot, desired)
    c = _cos(thc)
    s = _sin(thc)
    e_d = c * dx + s * dy
    e_l = c * dy - s * dx
    if not _isfinite(e_d + e_l + d_th) and not (
        _isfinite(e_d) and _isfinite(e_l) and _isfinite(d_th)
    ):
        raise ValueError(
            f"tracking error overflows: robot {robot} and desired {desired} too far apart"
        )
    e_th = _remainder(d_th, TWO_PI)  # wrap_angle, inlined on the hot path
    return e_d, e_l, math.pi if e_th == -math.pi else e_th


def finite_command(v: float, w: float) -> Command:
    """``Command(v, w)``, or ValueError if either overflowed."""
    if math.isfinite(v) and math.isfinite(w):
        return Command(v, w)
    raise ValueError(f"command overflows (v={v!r}, w={w!r}): inputs out of range")


def ramp_factor(t_s: float, tau_s: float) -> float:
    """Start-up ramp r(t) = 1 - exp(-t/tau) in [0, 1]; 1 when tau = 0 (no ramp)."""
    if tau_s <= 0.0:
        return 1.0
    return -math.expm1(-t_s / tau_s)
