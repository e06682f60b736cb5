"""The two baseline trackers: backstepping (eq 26) and pure pursuit.

Both are memoryless laws (vc, wc) = law(gains, ramp time, eq 3 error, vd, wd) whose
only state is the start-up ramp's time; :class:`RampTracker` is the wrapper they share
(error, checks, law, then advance the ramp). Imported through
:mod:`neurotrack.controllers`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from neurotrack.geometry import Command, DesiredState, Pose, TrackingError, wrap_angle
from neurotrack.trackers_base import (
    check_gain,
    check_step_inputs,
    finite_command,
    gains_as_floats,
    pose_error,
    ramp_factor,
)

_HALF_PI = 0.5 * math.pi

P = TypeVar("P")
RampLaw = Callable[[P, float, float, float, float, float, float], tuple[float, float]]
"""law(params, t_s, e_d, e_l, e_theta, vd, wd) -> (vc [m/s], wc [rad/s])."""


@dataclass(frozen=True, slots=True)
class RampState:
    """State of a memoryless law with the start-up ramp: t_s [s] since start/reset."""

    t_s: float = 0.0


def ramp_law_step(
    law: RampLaw[P], params: P, state: RampState, error: TrackingError,
    vd: float, wd: float, dt: float,
) -> tuple[Command, RampState]:
    """Pure step of a memoryless law; arguments and errors as :func:`neural_step`."""
    check_step_inputs(error.e_d, error.e_l, error.e_theta, vd, wd, dt)
    v, w = law(params, state.t_s, error.e_d, error.e_l, wrap_angle(error.e_theta), vd, wd)
    return finite_command(v, w), RampState(state.t_s + dt)


class RampTracker(Generic[P]):
    """A memoryless law behind the ``Tracker`` interface; its state is the ramp time.

    Args:
        params: the law's gains.
        law: the float kernel, evaluated at the ramp time of this instant.
    """

    __slots__ = ("_law", "_t_s", "params")

    def __init__(self, params: P, law: RampLaw[P]) -> None:
        self.params = params
        self._law = law
        self._t_s = 0.0

    def reset(self) -> None:
        """Restart the ramp from t = 0."""
        self._t_s = 0.0

    def step(self, robot: Pose, desired: DesiredState, dt: float) -> Command:
        """Command for the next ``dt`` [s]."""
        e_d, e_l, e_th = pose_error(robot, desired)
        check_step_inputs(e_d, e_l, e_th, desired.v, desired.w, dt)
        v, w = self._law(self.params, self._t_s, e_d, e_l, e_th, desired.v, desired.w)
        cmd = finite_command(v, w)
        self._t_s += dt  # not reached if the step raised: the state is unchanged
        return cmd


# --------------------------------------------------------------------------- backstepping


@dataclass(frozen=True, slots=True)
class BacksteppingParams:
    """Gains of the backstepping law (eq 26). Defaults: the paper's comparison run.

    Attributes:
        c1: along-track gain [1/s], > 0.
        c2: lateral gain [rad/m^2], > 0.
        c3: heading gain [rad/m], > 0.
        tau_s: start-up ramp time constant [s], >= 0 (0 = no ramp).
    """

    c1: float = 10.0
    c2: float = 2.0
    c3: float = 4.0
    tau_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "c3"):
            check_gain(name, getattr(self, name), positive=True)
        check_gain("tau_s", self.tau_s, positive=False)
        gains_as_floats(self)


def backstepping_law(
    p: BacksteppingParams, t_s: float, e_d: float, e_l: float, e_th: float, vd: float, wd: float
) -> tuple[float, float]:
    """Float kernel of eq 26 with the ramp: (vc [m/s], wc [rad/s])."""
    r = ramp_factor(t_s, p.tau_s)
    vdr = r * vd
    v = p.c1 * e_d + vdr * math.cos(e_th)
    w = r * wd + vdr * (p.c2 * e_l + p.c3 * math.sin(e_th))
    return v, w


def backstepping_step(
    params: BacksteppingParams, state: RampState, error: TrackingError,
    vd: float, wd: float, dt: float,
) -> tuple[Command, RampState]:
    """Pure step of eq 26; arguments and errors as :func:`neural_step`."""
    return ramp_law_step(backstepping_law, params, state, error, vd, wd, dt)


class BacksteppingTracker(RampTracker[BacksteppingParams]):
    """The conventional backstepping law of eq 26 (the paper's comparison)."""

    name = "backstepping"
    __slots__ = ()

    def __init__(self, params: BacksteppingParams | None = None) -> None:
        super().__init__(BacksteppingParams() if params is None else params, backstepping_law)


# --------------------------------------------------------------------------- pure pursuit


@dataclass(frozen=True, slots=True)
class PurePursuitParams:
    """Pure-pursuit baseline.

    Attributes:
        lookahead_m: goal distance L ahead of the desired point along the path [m], > 0.
        tau_s: start-up ramp time constant for the speed [s], >= 0.
    """

    lookahead_m: float = 0.5
    tau_s: float = 0.5

    def __post_init__(self) -> None:
        check_gain("lookahead_m", self.lookahead_m, positive=True)
        check_gain("tau_s", self.tau_s, positive=False)
        gains_as_floats(self)


def pure_pursuit_law(
    p: PurePursuitParams, t_s: float, e_d: float, e_l: float, e_th: float, vd: float, wd: float
) -> tuple[float, float]:
    """Float kernel of the pure-pursuit baseline: (vc [m/s], wc [rad/s]).

    Goal point: the desired pose carried an arc length L along the desired path's
    local circle (curvature wd/vd from the desired state; a straight segment along
    the desired heading when vd = 0), expressed in the robot frame. On a line or a
    circle this point lies exactly on the path. Speed: the ramped desired speed, with
    no along-track correction (so a robot behind or ahead of the timed reference keeps
    that offset; it converges onto the path, not onto the timed point).
    (The arc's heading change L wd / vd is capped at +-pi.) Curvature:
    the pure-pursuit arc 2 sin(alpha) / d to the goal at bearing alpha and distance d,
    with d floored at L/2 (bounded curvature |k| <= 4/L near the goal) and a full
    turn (sin alpha = +-1) when the goal is behind.
    """
    r = ramp_factor(t_s, p.tau_s)
    big_l = p.lookahead_m
    # Half the arc's heading change, L wd / (2 vd) [rad], capped at pi/2: a lookahead
    # past half a lap of a tight desired circle (vd -> 0 with wd != 0) means nothing.
    half = min(max(0.5 * big_l * wd / vd, -_HALF_PI), _HALF_PI) if vd > 0.0 else 0.0
    chord = big_l * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
    g_d = e_d + chord * math.cos(e_th + half)
    g_l = e_l + chord * math.sin(e_th + half)
    dist = math.hypot(g_d, g_l)
    if g_d < 0.0:  # goal behind: turn fully toward it
        return r * vd, r * vd * (-2.0 if g_l < 0.0 else 2.0) / max(dist, 0.5 * big_l)
    sin_alpha = g_l / dist if dist > 0.0 else 0.0
    v = r * vd
    return v, v * 2.0 * sin_alpha / max(dist, 0.5 * big_l)


def pure_pursuit_step(
    params: PurePursuitParams, state: RampState, error: TrackingError,
    vd: float, wd: float, dt: float,
) -> tuple[Command, RampState]:
    """Pure step of the pure-pursuit baseline; arguments and errors as :func:`neural_step`."""
    return ramp_law_step(pure_pursuit_law, params, state, error, vd, wd, dt)


class PurePursuitTracker(RampTracker[PurePursuitParams]):
    """Pure pursuit toward a lookahead point on the desired path (a baseline).

    The goal is the desired pose carried ``lookahead_m`` along the desired path's local
    arc (curvature wd / vd), the speed is the ramped vd with no along-track correction;
    details in :func:`pure_pursuit_law`.
    """

    name = "pure_pursuit"
    # It keeps any along-track offset, so a stop's lead (the daemon's speed_lag_s)
    # would leave it short of the end for good: the daemon gives it none.
    corrects_along_track = False
    __slots__ = ()

    def __init__(self, params: PurePursuitParams | None = None) -> None:
        super().__init__(PurePursuitParams() if params is None else params, pure_pursuit_law)
