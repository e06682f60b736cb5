"""The neural tracker with a bounded, smooth turn channel (kind ``neural_bounded``).

The paper's speed channel is a shunting neuron (eq 9), so |vc - vd cos eth| <= B
whatever the error, and vc cannot jump when the error does. Its turn channel (eq 11),
wc = wd + k2 vd eL + k3 vd sin(eth), has neither property: a 0.5 m lateral jump steps
wc by k2 vd 0.5 in one period, and 100 m off wc is in the hundreds of rad/s. This
kind applies the same shunting idea to the turn: eq 11's correction

    u = vd (k2 eL + k3 sin eth)                                   [rad/s]

drives a second shunting neuron ws, with rate Aw and bounds +-Bw, through the input
q = (Aw / Bw) u (the scale gives the neuron unit gain for small u)::

    dws/dt = -Aw ws + (Bw - ws) f(q) - (Bw + ws) g(q)
    vc = vs + vd cos(eth)                                          (eq 10, unchanged)
    wc = wd + ws                                                   (replaces eq 11)

Both neurons are stepped exactly over each period (zero-order hold on their input,
:func:`neurotrack.neuron.shunting_zoh`): the new state is a convex combination of
the old one and the fixed point Bw q / (Aw + |q|) = u / (1 + |u| / Bw), both in
[-Bw, Bw]. Hence, for any error and any control period,

* |wc - wd| <= Bw (so |wc| <= |wd| + Bw), and |vc - vd cos eth| <= B, as in the paper;
* ws is a state: an error jump changes the *rate* of ws, not ws, so wc moves by at
  most (1 - exp(-Aw (1 + |u| / Bw) dt)) 2 Bw in the period after the jump;
* for |u| << Bw the fixed point is u: the law is eq 11 seen through a first-order lag
  of time constant 1/Aw, whatever Bw; Bw only bounds it (and softens it near Bw).

The stability argument (what carries over from the paper's eqs 12-16, what the lag
costs: the linearised loop needs Aw k3 > k2 vd) is in docs/PAPER.md. The start-up
ramp scales vd and wd as in the other kinds (and so u). B = D is enforced as for
``neural``; the turn neuron is symmetric (its lower bound is -Bw) by construction.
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

# A neuron input this large gives E = exp(-(A + |u|) dt) = 0 and the fixed point +-B
# for any dt >= 1e-290 s: what an overflowed (infinite) input would mean.
_HUGE_INPUT = 1e300


@dataclass(frozen=True, slots=True)
class NeuralBoundedParams:
    """Gains of the bounded-turn neural tracker. Defaults: the paper's straight-line run
    for the gains they share with ``neural``, and Aw = Bw = 10 (within 7 % of ``neural``
    on every metric of the paper's runs: docs/PAPER.md).

    Attributes:
        a: speed neuron decay rate A [1/s], >= 0.
        b: speed neuron upper bound B [m/s], > 0.
        d: speed neuron lower bound D [m/s], > 0; must equal B (the stability proof).
        k2: lateral gain [rad/m^2] in the turn neuron's input u, > 0.
        k3: heading gain [rad/m] in u, > 0.
        a_w: turn neuron rate Aw [1/s], > 0: its lag is 1/Aw (the loop needs Aw k3 > k2 vd).
        b_w: turn bound Bw [rad/s], > 0: |wc - wd| <= Bw always.
        tau_s: start-up ramp time constant [s], >= 0 (0 = no ramp).

    Raises:
        ValueError: naming the gain that is out of range, or if B != D.
    """

    a: float = 5.0
    b: float = 3.0
    d: float = 3.0
    k2: float = 5.0
    k3: float = 2.0
    a_w: float = 10.0
    b_w: float = 10.0
    tau_s: float = 0.5

    def __post_init__(self) -> None:
        check_gain("a", self.a, positive=False)
        for name in ("b", "d", "k2", "k3", "a_w", "b_w"):
            check_gain(name, getattr(self, name), positive=True)
        check_gain("tau_s", self.tau_s, positive=False)
        gains_as_floats(self)
        if self.b != self.d:
            raise ValueError(
                f"gains b and d must be equal (the stability proof needs B = D), "
                f"got b={self.b!r} d={self.d!r}"
            )


@dataclass(frozen=True, slots=True)
class NeuralBoundedState:
    """State: speed neuron vs [m/s] in [-D, B], turn neuron ws [rad/s] in [-Bw, Bw],
    ramp time t_s [s] >= 0."""

    vs: float = 0.0
    ws: float = 0.0
    t_s: float = 0.0


def neural_bounded_law(
    p: NeuralBoundedParams, vs: float, ws: float, t_s: float,
    e_d: float, e_l: float, e_th: float, vd: float, wd: float, dt: float,
) -> tuple[float, float, float, float]:
    """The law on bare floats (inputs already checked): the command uses vs, ws at t_k.

    Args:
        p: gains. vs, ws: neuron states at t_k [m/s, rad/s]. t_s: ramp time [s].
        e_d, e_l: eq 3 errors [m]. e_th: heading error [rad] in (-pi, pi].
        vd: desired speed before the ramp [m/s], >= 0. wd: desired yaw rate [rad/s].
        dt: control period [s], > 0.

    Returns:
        (vc [m/s], wc [rad/s], vs after dt [m/s], ws after dt [rad/s]).
    """
    tau = p.tau_s
    r = 1.0 if tau <= 0.0 else -_expm1(-t_s / tau)
    vdr = r * vd
    a_w = p.a_w
    b_w = p.b_w
    g = p.k2 * e_l + p.k3 * _sin(e_th)
    q = vdr * g * (a_w / b_w)  # eq 11's correction, scaled: the turn neuron's input
    if not _isfinite(q):  # |k2 eL| ~1e308: overflowed, but the neuron saturates anyway
        q = 0.0 if vdr == 0.0 or g == 0.0 else math.copysign(_HUGE_INPUT, g)
    return (vs + vdr * _cos(e_th), r * wd + ws,
            shunting_zoh(vs, e_d, p.a, p.b, p.d, dt), shunting_zoh(ws, q, a_w, b_w, b_w, dt))


def neural_bounded_step(
    params: NeuralBoundedParams, state: NeuralBoundedState, error: TrackingError,
    vd: float, wd: float, dt: float,
) -> tuple[Command, NeuralBoundedState]:
    """Pure step; arguments and errors as :func:`neurotrack.controllers.neural_step`.

    Raises:
        ValueError: non-finite input, dt <= 0, vd < 0, a state outside its range,
            or an overflowing command.
    """
    check_step_inputs(error.e_d, error.e_l, error.e_theta, vd, wd, dt)
    if not (-params.d <= state.vs <= params.b and -params.b_w <= state.ws <= params.b_w
            and 0.0 <= state.t_s < math.inf):
        raise ValueError(f"neural_bounded state out of range: {state}")
    v, w, vs, ws = neural_bounded_law(params, state.vs, state.ws, state.t_s, error.e_d,
                                      error.e_l, wrap_angle(error.e_theta), vd, wd, dt)
    return finite_command(v, w), NeuralBoundedState(vs, ws, state.t_s + dt)


class NeuralBoundedTracker:
    """The neural tracker with a shunting turn channel; see the module docstring."""

    name = "neural_bounded"
    __slots__ = ("_t_s", "_vs", "_ws", "params")

    def __init__(self, params: NeuralBoundedParams | None = None) -> None:
        self.params = NeuralBoundedParams() if params is None else params
        self._vs = self._ws = self._t_s = 0.0

    @property
    def state(self) -> NeuralBoundedState:
        """The current (vs, ws, t_s)."""
        return NeuralBoundedState(self._vs, self._ws, self._t_s)

    def reset(self) -> None:
        """Restart from rest: vs = ws = 0, ramp time 0."""
        self._vs = self._ws = self._t_s = 0.0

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
        v, w, vs, ws = neural_bounded_law(self.params, self._vs, self._ws, self._t_s,
                                          e_d, e_l, e_th, vd, wd, dt)
        cmd = Command(v, w) if _isfinite(v + w) else finite_command(v, w)
        self._vs = vs  # not reached if the step raised: the state is unchanged
        self._ws = ws
        self._t_s += dt
        return cmd
