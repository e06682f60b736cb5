"""The neural, bounded-turn neural and backstepping trackers and the rover model,
vectorised over N robots.

For parameter sweeps (``neurotrack tune``): N robots (start poses and, optionally,
per-robot gains) follow one shared reference, optionally seeing their pose through a
:class:`PoseSensor` (Gaussian noise, a pose rate slower than the control rate,
``neurotrack.batch_sensor``). The formulas are those of ``neurotrack.controllers`` and
``neurotrack.rover`` term for term, so the numbers equal the scalar path's to
rounding (tests/unit/test_batch.py checks 1e-12). Two rearrangements keep the hot
path free of per-robot trigonometry, which costs ~15 ns per element in numpy:

* cos/sin of the heading error come from the angle-difference identities with the
  (scalar) desired heading: cos(thd - thc) = cos thd cos thc + sin thd sin thc;
* each robot carries (cos theta, sin theta) and rotates it by the exact arc angle
  every step (half-angle sine from its Taylor series for |w dt / 2| <= 0.5, cosine
  from sqrt(1 - sin^2); numpy's sin/cos otherwise), re-deriving it from theta every
  ``RESYNC_STEPS`` steps so rounding cannot accumulate.

Rovers with a lag or acceleration limits take the general (slower) path: the same
closed-form actuator response and Simpson sub-steps as the scalar plant
(``batch_rover``).

The gains are ``neurotrack.batch_params``, the rover state and plant step
``neurotrack.batch_rover``; this module holds the controllers, the pose sensor and
``run_batch`` and re-exports the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from neurotrack.batch_params import (
    BatchBacksteppingParams,
    BatchNeuralBoundedParams,
    BatchNeuralParams,
)
from neurotrack.batch_rover import (
    RESYNC_STEPS,
    BatchRoverState,
    BatchWork,
    arc_into,
    batch_step_rover,
    clip_commands,
    is_ideal,
    simpson_step,
)
from neurotrack.batch_sensor import PoseSensor
from neurotrack.closedloop import control_steps
from neurotrack.geometry import DesiredState
from neurotrack.reference import Reference
from neurotrack.rover import RoverParams

__all__ = [
    "BATCH_KINDS",
    "RESYNC_STEPS",
    "BatchBacksteppingParams",
    "BatchNeuralBoundedParams",
    "BatchNeuralParams",
    "BatchResult",
    "BatchRoverState",
    "PoseSensor",
    "batch_backstepping_step",
    "batch_neural_bounded_step",
    "batch_neural_step",
    "batch_step_rover",
    "run_batch",
]

FloatArray = NDArray[np.float64]
BatchKind = Literal["neural", "neural_bounded", "backstepping"]
BatchParams = BatchNeuralParams | BatchNeuralBoundedParams | BatchBacksteppingParams
BATCH_KINDS: dict[str, type[BatchParams]] = {
    "neural": BatchNeuralParams,
    "neural_bounded": BatchNeuralBoundedParams,
    "backstepping": BatchBacksteppingParams,
}
_HUGE_INPUT = 1e300  # as trackers_bounded: an overflowed neuron input saturates it


def _ramp(t_s: float, tau_s: FloatArray) -> FloatArray | float:
    """Start-up ramp factor(s) r = 1 - exp(-t/tau) (1 where tau = 0)."""
    if tau_s.ndim == 0:
        return 1.0 if tau_s <= 0.0 else -math.expm1(-t_s / float(tau_s))
    safe = np.where(tau_s > 0.0, tau_s, 1.0)
    return np.where(tau_s > 0.0, -np.expm1(-t_s / safe), 1.0)


def _check_desired(desired: DesiredState, dt: float) -> None:
    vals = (desired.x, desired.y, desired.theta, desired.v, desired.w, dt)
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"desired state and dt must be finite, got {desired}, dt={dt!r}")
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    if desired.v < 0.0:
        raise ValueError(f"desired v must be >= 0 m/s, got {desired.v!r}")



def _errors_into(s: BatchRoverState, d: DesiredState, wk: BatchWork) -> None:
    """Eq 3 plus cos/sin of the heading error into wk.e_d, e_l, ce, se."""
    c, sn, tmp = s.cos_theta, s.sin_theta, wk.tmp
    np.subtract(d.x, s.x, out=wk.dx)
    np.subtract(d.y, s.y, out=wk.dy)
    np.multiply(c, wk.dx, out=wk.e_d)
    np.add(wk.e_d, np.multiply(sn, wk.dy, out=tmp), out=wk.e_d)  # c dx + s dy
    np.multiply(c, wk.dy, out=wk.e_l)
    np.subtract(wk.e_l, np.multiply(sn, wk.dx, out=tmp), out=wk.e_l)  # c dy - s dx
    cd, sd = math.cos(d.theta), math.sin(d.theta)
    np.multiply(c, cd, out=wk.ce)
    np.add(wk.ce, np.multiply(sn, sd, out=tmp), out=wk.ce)  # cos(thd - thc)
    np.multiply(c, sd, out=wk.se)
    np.subtract(wk.se, np.multiply(sn, cd, out=tmp), out=wk.se)  # sin(thd - thc)


def _check_finite_commands(v: FloatArray, w: FloatArray) -> None:
    if not (np.isfinite(v).all() and np.isfinite(w).all()):
        raise ValueError("batch command overflows: inputs out of range")


def _shunting_into(y: FloatArray, e: FloatArray, a: FloatArray, b: FloatArray, dt: float,
                   wk: BatchWork) -> None:
    """Eq 9's exact step in place on ``y`` (bounds +-b), the input ``e`` held over dt.

    Uses wk.dx, wk.dy and wk.tmp as scratch (``e`` must not be one of them).
    """
    rate, veq = wk.dx, wk.dy
    np.add(np.abs(e, out=rate), a, out=rate)  # A + |e|
    resting = None
    if np.any(a == 0.0):
        resting = rate == 0.0  # A = 0 and e = 0: dy/dt = 0, the state is held
        np.copyto(rate, 1.0, where=resting)
    np.divide(e, rate, out=veq)
    np.multiply(veq, b, out=veq)  # B (e / (A + |e|)); the lower bound is -B (B = D)
    np.exp(np.multiply(rate, -dt, out=wk.tmp), out=wk.tmp)  # E = exp(-(A + |e|) dt)
    if resting is not None:
        np.copyto(wk.tmp, 1.0, where=resting)
    np.subtract(y, veq, out=y)
    np.multiply(y, wk.tmp, out=y)
    np.add(y, veq, out=y)  # v_eq + (y - v_eq) E
    np.minimum(y, b, out=y)
    np.maximum(y, -b, out=y)


def _neural_into(p: BatchNeuralParams, vs: FloatArray, t_s: float, s: BatchRoverState,
                 d: DesiredState, dt: float, v: FloatArray, w: FloatArray, wk: BatchWork) -> None:
    """Eqs 9-11 in place: commands into (v, w), the neuron advanced in ``vs``."""
    _errors_into(s, d, wk)
    r = _ramp(t_s, p.tau_s)
    vdr = r * d.v
    np.add(vs, np.multiply(wk.ce, vdr, out=v), out=v)  # vs + vdr cos eth
    np.multiply(wk.e_l, p.k2, out=w)
    np.add(w, np.multiply(wk.se, p.k3, out=wk.tmp), out=w)
    np.multiply(w, vdr, out=w)
    np.add(w, r * d.w, out=w)  # r wd + vdr (k2 e_l + k3 sin eth)
    _check_finite_commands(v, w)
    _shunting_into(vs, wk.e_d, p.a, p.b, dt, wk)


def _neural_bounded_into(p: BatchNeuralBoundedParams, vs: FloatArray, ws: FloatArray,
                         t_s: float, s: BatchRoverState, d: DesiredState, dt: float,
                         v: FloatArray, w: FloatArray, wk: BatchWork) -> None:
    """The bounded-turn law in place: commands into (v, w), both neurons advanced."""
    _errors_into(s, d, wk)
    r = _ramp(t_s, p.tau_s)
    vdr = r * d.v
    np.add(vs, np.multiply(wk.ce, vdr, out=v), out=v)  # vs + vdr cos eth
    u = wk.tmp2
    with np.errstate(over="ignore", invalid="ignore"):  # 1e308 m off: handled below
        np.multiply(wk.e_l, p.k2, out=u)
        np.add(u, np.multiply(wk.se, p.k3, out=wk.tmp), out=u)  # k2 e_l + k3 sin eth
        np.multiply(u, vdr, out=u)  # eq 11's correction ...
        np.multiply(u, np.divide(p.a_w, p.b_w), out=u)  # ... scaled: the turn neuron's input
        if not np.isfinite(u).all():  # overflowed (|k2 e_l| ~1e308): the neuron saturates
            g = np.add(p.k2 * wk.e_l, p.k3 * wk.se)
            bad = ~np.isfinite(u)
            zero = (np.broadcast_to(vdr, u.shape)[bad] == 0.0) | (g[bad] == 0.0)
            u[bad] = np.where(zero, 0.0, np.copysign(_HUGE_INPUT, g[bad]))
    np.add(ws, r * d.w, out=w)  # r wd + ws(t_k)
    _check_finite_commands(v, w)
    _shunting_into(vs, wk.e_d, p.a, p.b, dt, wk)
    _shunting_into(ws, u, p.a_w, p.b_w, dt, wk)


def _backstepping_into(p: BatchBacksteppingParams, t_s: float, s: BatchRoverState,
                       d: DesiredState, v: FloatArray, w: FloatArray, wk: BatchWork) -> None:
    """Eq 26 in place: commands into (v, w)."""
    _errors_into(s, d, wk)
    r = _ramp(t_s, p.tau_s)
    vdr = r * d.v
    np.multiply(wk.e_d, p.c1, out=v)
    np.add(v, np.multiply(wk.ce, vdr, out=wk.tmp), out=v)  # c1 eD + vdr cos eth
    np.multiply(wk.e_l, p.c2, out=w)
    np.add(w, np.multiply(wk.se, p.c3, out=wk.tmp), out=w)
    np.multiply(w, vdr, out=w)
    np.add(w, r * d.w, out=w)
    _check_finite_commands(v, w)


def batch_neural_step(
    p: BatchNeuralParams, vs: FloatArray, t_s: float, s: BatchRoverState,
    desired: DesiredState, dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs 9-11 for N robots at ramp time ``t_s`` [s]: returns (v, w, vs after dt).

    Raises:
        ValueError: non-finite desired state or dt, dt <= 0, vd < 0, overflow.
    """
    _check_desired(desired, dt)
    v, w, vs_next = np.empty(s.n), np.empty(s.n), np.array(vs, dtype=np.float64)
    _neural_into(p, vs_next, t_s, s, desired, dt, v, w, BatchWork(s.n))
    return v, w, vs_next


def batch_neural_bounded_step(
    p: BatchNeuralBoundedParams, vs: FloatArray, ws: FloatArray, t_s: float,
    s: BatchRoverState, desired: DesiredState, dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The bounded-turn law for N robots at ramp time ``t_s`` [s]: (v, w, vs, ws after dt).

    Raises:
        ValueError: non-finite desired state or dt, dt <= 0, vd < 0, overflow.
    """
    _check_desired(desired, dt)
    v, w = np.empty(s.n), np.empty(s.n)
    vs_next, ws_next = np.array(vs, dtype=np.float64), np.array(ws, dtype=np.float64)
    _neural_bounded_into(p, vs_next, ws_next, t_s, s, desired, dt, v, w, BatchWork(s.n))
    return v, w, vs_next, ws_next


def batch_backstepping_step(
    p: BatchBacksteppingParams, t_s: float, s: BatchRoverState, desired: DesiredState, dt: float,
) -> tuple[FloatArray, FloatArray]:
    """Eq 26 for N robots at ramp time ``t_s`` [s]: returns (v, w)."""
    _check_desired(desired, dt)
    v, w = np.empty(s.n), np.empty(s.n)
    _backstepping_into(p, t_s, s, desired, v, w, BatchWork(s.n))
    return v, w


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Per-robot summary of a batch run (arrays of shape (N,), SI units).

    ``settle_time_s`` is ``Trajectory.metrics``'s settle time (NaN where the run ends
    outside the band); ``max_abs_dv_dt`` / ``max_abs_dw_dt`` exclude the step from rest
    (``v_cmd_0`` is that step, as in ``neurotrack.metrics``). Errors are of the true pose.
    """

    kind: str
    final: BatchRoverState
    final_pos_error_m: FloatArray
    rms_pos_error_m: FloatArray
    max_pos_error_m: FloatArray
    v_cmd_0: FloatArray
    w_cmd_0: FloatArray
    max_abs_v_cmd: FloatArray
    max_abs_w_cmd: FloatArray
    max_abs_dv_dt: FloatArray
    max_abs_dw_dt: FloatArray
    settle_time_s: FloatArray


class _Summary:
    """Running per-robot error and command statistics (in place)."""

    def __init__(self, n: int, band_m: float) -> None:
        self.sum_sq, self.max_err, self.err = np.zeros(n), np.zeros(n), np.zeros(n)
        self.max_v, self.max_w, self.max_dv, self.max_dw = (np.zeros(n) for _ in range(4))
        self.v0, self.w0, self.v_prev, self.w_prev = (np.zeros(n) for _ in range(4))
        self.tmp = np.zeros(n)
        self.last_out = np.full(n, -1, dtype=np.int64)  # last sample outside the band
        self.band_m = band_m

    def add(self, k: int, s: BatchRoverState, d: DesiredState, v: FloatArray, w: FloatArray,
            dt: float) -> None:
        # sqrt(dx^2 + dy^2), not np.hypot (5x slower here; equal to rounding at these sizes)
        np.square(np.subtract(d.x, s.x, out=self.err), out=self.err)
        self.err += np.square(np.subtract(d.y, s.y, out=self.tmp), out=self.tmp)
        self.sum_sq += self.err
        np.sqrt(self.err, out=self.err)
        np.maximum(self.max_err, self.err, out=self.max_err)
        np.copyto(self.last_out, k, where=self.err >= self.band_m)
        np.maximum(self.max_v, np.abs(v, out=self.tmp), out=self.max_v)
        np.maximum(self.max_w, np.abs(w, out=self.tmp), out=self.max_w)
        if k == 0:
            np.copyto(self.v0, v)
            np.copyto(self.w0, w)
        else:
            for q, prev, peak in ((v, self.v_prev, self.max_dv), (w, self.w_prev, self.max_dw)):
                np.abs(np.subtract(q, prev, out=self.tmp), out=self.tmp)
                np.maximum(peak, np.divide(self.tmp, dt, out=self.tmp), out=peak)
        np.copyto(self.v_prev, v)
        np.copyto(self.w_prev, w)

    def settle_times(self, n_steps: int, dt: float) -> FloatArray:
        """First sample time after which the error stays in the band; NaN if it ends out."""
        t = (self.last_out + 1).astype(np.float64) * dt
        return np.where(self.last_out == n_steps, np.nan, t)


def _check_run(kind: str, params: BatchParams, n: int) -> None:
    if kind not in BATCH_KINDS:
        raise ValueError(f"unknown batch kind {kind!r}; valid kinds: {', '.join(BATCH_KINDS)}")
    wanted = BATCH_KINDS[kind]
    if not isinstance(params, wanted):
        raise ValueError(f"kind {kind!r} needs {wanted.__name__}, got {type(params).__name__}")
    for f in fields(params):
        arr = getattr(params, f.name)
        if arr.ndim == 1 and arr.shape[0] != n:
            raise ValueError(f"gain {f.name} has {arr.shape[0]} values for {n} robots")


_Law = Callable[[float, BatchRoverState, DesiredState, float, FloatArray, FloatArray,
                 BatchWork], None]


def _law(params: BatchParams, n: int) -> _Law:
    """The kind's kernel as law(t_s, pose, desired, dt, v, w, work), owning its state."""
    if isinstance(params, BatchNeuralParams):
        vs = np.zeros(n)
        return lambda t, s, d, dt, v, w, wk: _neural_into(params, vs, t, s, d, dt, v, w, wk)
    if isinstance(params, BatchNeuralBoundedParams):
        vs_b, ws = np.zeros(n), np.zeros(n)
        return lambda t, s, d, dt, v, w, wk: _neural_bounded_into(
            params, vs_b, ws, t, s, d, dt, v, w, wk)
    return lambda t, s, d, dt, v, w, wk: _backstepping_into(params, t, s, d, v, w, wk)


def run_batch(
    kind: BatchKind, params: BatchParams, reference: Reference, rover_params: RoverParams,
    starts: ArrayLike, dt: float, duration_s: float, *,
    sensor: PoseSensor | None = None, settle_band_m: float = 0.05,
    on_step: Callable[[int, int], None] | None = None,
) -> BatchResult:
    """``closedloop.run_closed_loop`` for N robots at once, keeping per-robot summaries.

    Same sampling (k = 0..n, a command at every sample, robots start at rest at
    ``starts`` (N, 3)); ``rms_pos_error_m`` etc. as in ``Trajectory.metrics``, with
    the settling band ``settle_band_m`` [m]. ``sensor``: what the controllers see of
    the pose (default: the true pose every period, as ``run_closed_loop``).
    ``on_step(k, n)``, if given, is called after each of the n + 1 samples (progress).

    Raises:
        ValueError: bad kind / params / starts / dt / duration / band, or a per-robot
            gain array whose length is not N.
    """
    n_steps = control_steps(dt, duration_s)
    if not (math.isfinite(settle_band_m) and settle_band_m > 0.0):
        raise ValueError(f"settle_band_m must be finite and > 0, got {settle_band_m!r}")
    s = BatchRoverState.at_rest(starts)
    _check_run(kind, params, s.n)
    sensor = PoseSensor() if sensor is None else sensor
    rng, seen, sample = np.random.default_rng(sensor.seed), s, -1
    law, v, w = _law(params, s.n), np.empty(s.n), np.empty(s.n)
    wk, summary, ideal = BatchWork(s.n), _Summary(s.n, settle_band_m), is_ideal(rover_params)
    for k in range(n_steps + 1):
        d = reference.sample(k * dt)
        _check_desired(d, dt)
        if not sensor.perfect and sensor.sample_index(k, dt) > sample:
            seen, sample = sensor.measure(s, rng), sensor.sample_index(k, dt)
        law(k * dt, s if sensor.perfect else seen, d, dt, v, w, wk)
        summary.add(k, s, d, v, w, dt)
        if on_step is not None:
            on_step(k, n_steps)
        if k == n_steps:
            break
        uv, uw = clip_commands(rover_params, v, w)
        if ideal:
            arc_into(s, uv, uw, dt, (k + 1) % RESYNC_STEPS == 0, wk)
        else:
            s = simpson_step(rover_params, s, uv, uw, dt)
    return BatchResult(kind, s, summary.err.copy(), np.sqrt(summary.sum_sq / (n_steps + 1)),
                       summary.max_err, summary.v0, summary.w0, summary.max_v, summary.max_w,
                       summary.max_dv, summary.max_dw, summary.settle_times(n_steps, dt))
