"""The paper's neural tracker (eqs 9-11): gains, state, the pure step and the tracker.

vc = vs + vd cos(eth), wc = wd + k2 vd eL + k3 vd sin(eth), with the shunting neuron
vs of eq 9 stepped exactly (:mod:`neurotrack.neuron`) and the desired velocities
scaled by the start-up ramp. The command at a step uses vs(t_k); vs is then advanced
over ``dt``, so the first command after construction or ``reset()`` is exactly (0, 0)
with tau > 0. B == D is enforced (the Lyapunov proof, eqs 13-16, needs it).
Imported through :mod:`neurotrack.controllers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import cos as _cos
from math import expm1 as _expm1
from math import isfinite as _isfinite
from math import sin as _sin

from neurotrack.geometry import Command, DesiredState, Pose, TrackingError, wrap_angle
from neurotrack.neuron import shunting_zoh
from neurotrack.trackers_base import (
    check_gain,
    check_step_inputs,
    finite_command,
    gains_as_floats,
    pose_error,
)


@dataclass(frozen=True, slots=True)
class NeuralParams:
    """Gains of the neural tracker (eqs 9-11). Defaults: the paper's straight-line run.

    Attributes:
        a: neuron passive decay rate A [1/s], >= 0.
        b: neuron upper bound B [m/s], > 0.
        d: neuron lower bound D [m/s], > 0; must equal B (enforced: stability proof).
        k2: lateral gain [rad/m^2] (wc term k2 vd eL), > 0.
        k3: heading gain [rad/m] (wc term k3 vd sin eth), > 0.
        tau_s: start-up ramp time constant [s], >= 0 (0 = no ramp).

    Raises:
        ValueError: naming the gain that is out of range, or if B != D.
    """

    a: float = 5.0
    b: float = 3.0
    d: float = 3.0
    k2: float = 5.0
    k3: float = 2.0
    tau_s: float = 0.5

    def __post_init__(self) -> None:
        check_gain("a", self.a, positive=False)
        for name in ("b", "d", "k2", "k3"):
            check_gain(name, getattr(self, name), positive=True)
        check_gain("tau_s", self.tau_s, positive=False)
        gains_as_floats(self)
        if self.b != self.d:
            raise ValueError(
                f"gains b and d must be equal (the stability proof needs B = D), "
                f"got b={self.b!r} d={self.d!r}"
            )


@dataclass(frozen=True, slots=True)
class NeuralState:
    """Neural tracker state: neuron output vs [m/s] in [-D, B], ramp time t_s [s] >= 0."""

    vs: float = 0.0
    t_s: float = 0.0


def neural_law(
    p: NeuralParams, vs: float, t_s: float,
    e_d: float, e_l: float, e_th: float, vd: float, wd: float, dt: float,
) -> tuple[float, float, float]:
    """Eqs 9-11 on bare floats: the one implementation of the neural law (inputs checked).

    :func:`neural_step` and :meth:`NeuralTracker.step` both run this; the batch kernel
    (:mod:`neurotrack.batch`) is checked against it.

    Args:
        p: gains. vs: neuron state [m/s] at t_k. t_s: ramp time [s].
        e_d, e_l: eq 3 errors [m]. e_th: heading error [rad] in (-pi, pi].
        vd: desired speed before the ramp [m/s], >= 0. wd: desired yaw rate [rad/s].
        dt: control period [s], > 0.

    Returns:
        (vc [m/s], wc [rad/s], vs after dt [m/s]).
    """
    tau = p.tau_s
    r = 1.0 if tau <= 0.0 else -_expm1(-t_s / tau)
    vdr = r * vd
    v = vs + vdr * _cos(e_th)
    w = r * wd + vdr * (p.k2 * e_l + p.k3 * _sin(e_th))
    return v, w, shunting_zoh(vs, e_d, p.a, p.b, p.d, dt)


def neural_step(
    params: NeuralParams, state: NeuralState, error: TrackingError,
    vd: float, wd: float, dt: float,
) -> tuple[Command, NeuralState]:
    """Pure step of the neural tracker.

    Args:
        params: gains.
        state: (vs, t_s) at this instant.
        error: eq 3 error (e_d [m], e_l [m], e_theta [rad]).
        vd: desired speed v0 before the ramp [m/s], >= 0.
        wd: desired yaw rate before the ramp [rad/s].
        dt: control period [s], > 0.

    Returns:
        (command to hold over dt, state at t + dt).

    Raises:
        ValueError: non-finite input, dt <= 0, vd < 0, a state outside its range,
            or an overflowing command.
    """
    check_step_inputs(error.e_d, error.e_l, error.e_theta, vd, wd, dt)
    if not (-params.d <= state.vs <= params.b and 0.0 <= state.t_s < math.inf):
        raise ValueError(f"neural state out of range: {state}")
    v, w, vs = neural_law(params, state.vs, state.t_s, error.e_d, error.e_l,
                          wrap_angle(error.e_theta), vd, wd, dt)
    return finite_command(v, w), NeuralState(vs, state.t_s + dt)


class NeuralTracker:
    """The paper's tracker (eqs 9-11) with the start-up ramp; see the module docstring."""

    name = "neural"
    __slots__ = ("_t_s", "_vs", "params")

    def __init__(self, params: NeuralParams | None = None) -> None:
        self.params = NeuralParams() if params is None else params
        self._vs = 0.0
        self._t_s = 0.0

    @property
    def state(self) -> NeuralState:
        """The current (vs, t_s)."""
        return NeuralState(self._vs, self._t_s)

    def reset(self) -> None:
        """Restart from rest: vs = 0, ramp time 0."""
        self._vs = 0.0
        self._t_s = 0.0

    def step(self, robot: Pose, desired: DesiredState, dt: float) -> Command:
        """Command for the next ``dt`` [s] given the robot pose and the desired state.

        Raises:
            ValueError: non-finite input, dt <= 0, vd < 0, overflowing error or command.
        """
        e_d, e_l, e_th = pose_error(robot, desired)
        vd = desired.v
        wd = desired.w
        if not _isfinite(vd + wd + dt) or dt <= 0.0 or vd < 0.0:
            check_step_inputs(e_d, e_l, e_th, vd, wd, dt)
        v, w, vs = neural_law(self.params, self._vs, self._t_s, e_d, e_l, e_th, vd, wd, dt)
        cmd = Command(v, w) if _isfinite(v + w) else finite_command(v, w)
        self._vs = vs  # not reached if the step raised: the state is unchanged
        self._t_s += dt
        return cmd
