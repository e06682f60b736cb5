"""The neural trackers' closed loop linearised around zero error (docs/PAPER.md, stability).

For a reference with constant desired velocities (vd, wd) -- the paper's line and
circle -- and the start-up ramp over (r = 1), the error dynamics of eq 4 under the
neural laws are autonomous. With x = (eD, eL, eth, vs) for ``neural`` and
x = (eD, eL, eth, vs, ws) for ``neural_bounded``, wc = wd + ws and
vc = vs + vd cos(eth), they are::

    deD/dt = wc eL - vs                     deL/dt = -wc eD + vd sin(eth)
    deth/dt = wd - wc                       dvs/dt = -(A + |eD|) vs + B eD      (B = D)
    dws/dt = -(Aw + |q|) ws + Bw q,   q = (Aw / Bw) vd (k2 eL + k3 sin eth)  (bounded)

(``neural`` has wc = wd + u instead of a ws state). The products |eD| vs and |q| ws
are second order, so the Jacobian at x = 0 is exact for the linearisation. For the
line (wd = 0) the lateral part of ``neural_bounded`` has the characteristic
polynomial s^3 + Aw s^2 + Aw k3 vd s + Aw k2 vd^2 (Bw drops out), Hurwitz iff
Aw k3 > k2 vd (Routh); the paper's law gives s^2 + k3 vd s + k2 vd^2, Hurwitz for any positive
gains. :func:`spectral_abscissa` decides the general case (circle) numerically.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from neurotrack.trackers_bounded import NeuralBoundedParams
from neurotrack.trackers_neural import NeuralParams

FloatArray = NDArray[np.float64]


def error_jacobian(params: NeuralParams | NeuralBoundedParams, vd: float, wd: float) -> FloatArray:
    """The closed-loop Jacobian at zero error for constant (vd [m/s], wd [rad/s]).

    Returns:
        (4, 4) for ``NeuralParams`` (state eD, eL, eth, vs), (5, 5) for
        ``NeuralBoundedParams`` (state eD, eL, eth, vs, ws); units SI.
    """
    a, b, k2, k3 = params.a, params.b, params.k2, params.k3
    if isinstance(params, NeuralBoundedParams):
        aw = params.a_w  # Bw (Aw / Bw) = Aw: the turn neuron has unit small-signal gain
        return np.array([
            [0.0, wd, 0.0, -1.0, 0.0],
            [-wd, 0.0, vd, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, -1.0],
            [b, 0.0, 0.0, -a, 0.0],
            [0.0, aw * vd * k2, aw * vd * k3, 0.0, -aw],
        ])
    return np.array([
        [0.0, wd, 0.0, -1.0],
        [-wd, 0.0, vd, 0.0],
        [0.0, -vd * k2, -vd * k3, 0.0],
        [b, 0.0, 0.0, -a],
    ])


def spectral_abscissa(params: NeuralParams | NeuralBoundedParams, vd: float, wd: float) -> float:
    """Largest real part of the linearised loop's eigenvalues [1/s]; < 0: locally stable."""
    return float(np.max(np.linalg.eigvals(error_jacobian(params, vd, wd)).real))


def turn_lag_condition(params: NeuralBoundedParams, vd: float) -> bool:
    """Routh-Hurwitz for the straight line: Aw k3 > k2 vd (vd [m/s] > 0).

    The turn neuron's lag must be fast enough for the heading term to damp the
    lateral loop; below it the lateral error oscillates (a limit cycle, bounded by
    the saturation at +-Bw).
    """
    return params.a_w * params.k3 > params.k2 * vd
