"""The shunting neuron of the paper's eq 9 and its exact zero-order-hold step.

Eq 9::

    dvs/dt = -A vs + (B - vs) f(eD) - (D + vs) g(eD),   f(x) = max(x, 0), g(x) = max(-x, 0)

With eD held constant over a control period (zero-order hold, which is what a
sampled controller does), f + g = |eD| and eq 9 is linear in vs with constant
coefficients::

    dvs/dt = -(A + |eD|) vs + (B f - D g)

so its exact solution over a step dt is::

    vs(t + dt) = E vs(t) + (1 - E) v_eq,   E = exp(-(A + |eD|) dt),
    v_eq = (B f - D g) / (A + |eD|)

E is in [0, 1] and v_eq is in [-D, B], so the new state is a convex combination of
two points of [-D, B]: it can never leave that interval, for any error (a 1 km
error simply gives E = 0 and vs = v_eq ~ +-B) and any control period. Forward
Euler, vs + dt (...), is not used because it leaves [-D, B] and diverges once
(A + |eD|) dt > 2. A final clamp guards against one-ulp rounding only.

The functions here are the float hot path: no allocation beyond the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import exp as _exp


def _check_gain(name: str, value: float, *, positive: bool) -> None:
    """Raise ValueError unless ``value`` is a finite real number of the right sign."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if not positive and value < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class NeuronParams:
    """Parameters of the shunting neuron (eq 9).

    Attributes:
        a: passive decay rate A [1/s], >= 0.
        b: upper bound B of vs [m/s], > 0.
        d: lower bound magnitude D of vs [m/s], > 0 (vs >= -D).

    Raises:
        ValueError: on construction, naming the bad parameter. B != D is allowed
            here (the neuron itself is well defined); the tracker enforces B == D
            because the paper's stability proof needs it.
    """

    a: float
    b: float
    d: float

    def __post_init__(self) -> None:
        _check_gain("a", self.a, positive=False)
        _check_gain("b", self.b, positive=True)
        _check_gain("d", self.d, positive=True)


def shunting_equilibrium(a: float, b: float, d: float, e_d: float) -> float:
    """The fixed point of eq 9 for a constant input: (B f(e) - D g(e)) / (A + |e|) [m/s].

    It is the state the exact step reaches as dt -> inf (E = 0), so it is computed by
    :func:`shunting_zoh` itself: one formula for the step and its fixed point.

    Args:
        a, b, d: A [1/s], B [m/s], D [m/s] (validated by the caller).
        e_d: driving-direction error eD [m], finite.

    Returns:
        The equilibrium in [-D, B]; 0 when A = 0 and eD = 0 (eq 9 is then dvs/dt = 0
        and any state is an equilibrium; 0 is the rest state).
    """
    return shunting_zoh(0.0, e_d, a, b, d, math.inf)


def shunting_zoh(vs: float, e_d: float, a: float, b: float, d: float, dt: float) -> float:
    """Advance eq 9 exactly over ``dt`` with ``e_d`` held (zero-order hold).

    Args:
        vs: current neuron state [m/s], in [-D, B].
        e_d: driving-direction error eD [m], finite.
        a, b, d: A [1/s] >= 0, B [m/s] > 0, D [m/s] > 0.
        dt: step [s], >= 0 (math.inf gives the fixed point).

    Returns:
        vs(t + dt) [m/s], in [-D, B] for every finite e_d and dt >= 0.
    """
    rate = a + abs(e_d)  # [1/s]
    if rate == 0.0:
        return vs  # A = 0 and eD = 0: dvs/dt = 0
    # v_eq = (B f - D g) / (A + |eD|); B (e / (A + e)): the ratio is <= 1 in floating
    # point, so v_eq <= B (and >= -D) however large the error.
    if e_d > 0.0:
        v_eq = b * (e_d / rate)
    elif e_d < 0.0:
        v_eq = -d * (-e_d / rate)
    else:
        v_eq = 0.0
    nxt = v_eq + (vs - v_eq) * _exp(-rate * dt)  # exp(...) in [0, 1]
    # Convex combination of two points of [-D, B]; clamp only absorbs rounding.
    if nxt > b:
        return b
    if nxt < -d:
        return -d
    return nxt


def neuron_step(params: NeuronParams, vs: float, e_d: float, dt: float) -> float:
    """Pure step of eq 9: validated wrapper around :func:`shunting_zoh`.

    Args:
        params: the neuron's A, B, D.
        vs: current state [m/s].
        e_d: driving-direction error eD [m] held over the step.
        dt: step [s].

    Returns:
        The next state [m/s], in [-D, B].

    Raises:
        ValueError: if vs, e_d or dt is not finite, dt < 0, or vs is outside [-D, B].
    """
    if not (math.isfinite(vs) and math.isfinite(e_d) and math.isfinite(dt)):
        raise ValueError(f"neuron_step needs finite inputs, got vs={vs!r} e_d={e_d!r} dt={dt!r}")
    if dt < 0.0:
        raise ValueError(f"dt must be >= 0 s, got {dt!r}")
    if not -params.d <= vs <= params.b:
        raise ValueError(f"vs={vs!r} is outside [-D, B] = [{-params.d}, {params.b}]")
    return shunting_zoh(vs, e_d, params.a, params.b, params.d, dt)


def forward_euler_step(vs: float, e_d: float, a: float, b: float, d: float, dt: float) -> float:
    """Forward Euler on eq 9, kept only as the counter-example the tests and docs cite.

    Unstable once (A + |eD|) dt > 2; never used by the controllers.
    """
    f = max(e_d, 0.0)
    g = max(-e_d, 0.0)
    return vs + dt * (-a * vs + (b - vs) * f - (d + vs) * g)
