"""Gain tuning with the batch simulator: sample gains, score them, pick the best.

What ``neurotrack tune`` (``sim/tune.py``) runs. For one tracker kind, ``n`` gain sets
are drawn log-uniformly from :data:`GAIN_SPACES` (seeded; the kind's defaults are
always candidate 0), rounded to three significant digits (the values that are
printed are the values that were simulated), and every set drives the rover from
every start of every mission in one vectorised run per mission
(``neurotrack.batch.run_batch``, N = sets x starts robots).

The score of a gain set (:class:`Scores`) is taken over all its runs:

* ``settle_s``: the mean settle time (|Pd - Pc| below the band to the end of the
  run, as ``neurotrack.metrics``), NaN if any run ends outside the band;
* ``max_dv_dt`` and ``max_dw_dt``: the largest change of the commanded v and w per
  period over dt, **counting the step from rest** (the first command): the velocity
  jumps the paper is about;
* ``rms_m``: the mean RMS position error.

Best (:func:`ranking`): among the **feasible** sets -- every run ends within the
band, the commands never ask for more than the rover's acceleration limits
(max_dv_dt <= max_accel_mps2, max_dw_dt <= max_yaw_accel_rad_s2), and for
``neural_bounded`` the turn neuron is fast enough for the fastest mission
(Aw k3 > k2 vd, docs/PAPER.md) -- the smallest mean RMS position error (objective
``rms``, the default) or the smallest mean settle time (``settle``), the other one
breaking ties. The constraints because a command the rover cannot follow is a jump in
all but name, and a gain set that leaves a run off the reference is not one to drive
with. RMS error by default because it counts both the approach from the start offset
and the tracking afterwards (corners, speed changes); settle time only discriminates
where the error can stay inside the band, on lines and circles -- on a waypoint path
the band is left at the corners, so every set "settles" only when the path stops. If
no set is feasible, the one closest to feasible comes first (fewest unsettled runs,
then the smallest excess over the limits) and :attr:`TuneResult.feasible` says so.
Search: :func:`sample_gains` draws the first round; :func:`refine_gains` draws later
rounds around the best sets so far.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neurotrack.batch import BATCH_KINDS, BatchKind, PoseSensor, run_batch
from neurotrack.controllers import make_tracker, tracker_gains
from neurotrack.geometry import Pose
from neurotrack.reference import Reference
from neurotrack.rover import RoverParams

FloatArray = NDArray[np.float64]
Progress = Callable[[int, int], None]
"""progress(done, total): simulated robot-steps so far and in all."""

# Log-uniform ranges (low, high) per gain; d follows b (B = D).
GAIN_SPACES: dict[str, dict[str, tuple[float, float]]] = {
    "neural": {"a": (0.5, 10.0), "b": (0.2, 5.0), "k2": (0.5, 20.0), "k3": (0.5, 10.0),
               "tau_s": (0.05, 2.0)},
    "neural_bounded": {"a": (0.5, 10.0), "b": (0.2, 5.0), "k2": (0.5, 20.0),
                       "k3": (0.5, 10.0), "a_w": (1.0, 30.0), "b_w": (0.2, 20.0),
                       "tau_s": (0.05, 2.0)},
    "backstepping": {"c1": (0.2, 20.0), "c2": (0.5, 20.0), "c3": (0.5, 10.0),
                     "tau_s": (0.05, 2.0)},
}
TUNE_KINDS: tuple[BatchKind, ...] = ("neural", "neural_bounded", "backstepping")


@dataclass(frozen=True, slots=True)
class Mission:
    """A reference to follow, its nominal start (at rest) and how long to run it [s]."""

    name: str
    reference: Reference
    start: Pose
    duration_s: float
    max_speed_mps: float  # the reference's largest vd [m/s] (for the Aw k3 > k2 vd check)


@dataclass(frozen=True, slots=True)
class TuneSetup:
    """Everything but the gains: rover, pose sensor, control period, missions, starts."""

    rover: RoverParams
    sensor: PoseSensor
    dt_s: float
    missions: tuple[Mission, ...]
    starts: tuple[tuple[Pose, ...], ...]  # per mission: the start poses (first = nominal)
    band_m: float = 0.05


@dataclass(frozen=True, eq=False)
class Scores:
    """Per gain set (arrays of shape (n,)), over all missions and starts; see the module."""

    kind: str
    gains: dict[str, FloatArray]
    settle_s: FloatArray
    unsettled: NDArray[np.int64]
    max_dv_dt: FloatArray
    max_dw_dt: FloatArray
    max_w: FloatArray
    rms_m: FloatArray
    feasible: NDArray[np.bool_]

    @property
    def n(self) -> int:
        """Number of gain sets."""
        return int(self.settle_s.shape[0])

    def gains_of(self, i: int) -> dict[str, float]:
        """The i-th gain set, as ``make_tracker`` keyword arguments."""
        return {name: float(values[i]) for name, values in self.gains.items()}


@dataclass(frozen=True, slots=True)
class TuneResult:
    """The best gain set of one kind (index into ``scores``) and whether it is feasible."""

    scores: Scores
    best: int
    feasible: bool


def round_sig(values: FloatArray, digits: int = 3) -> FloatArray:
    """Round to ``digits`` significant digits (what a config file will hold)."""
    out: FloatArray = np.array([float(f"{v:.{digits}g}") for v in values], dtype=np.float64)
    return out


def sample_gains(kind: str, n: int, rng: np.random.Generator,
                 b_w_max: float = math.inf) -> dict[str, FloatArray]:
    """``n`` gain sets of ``kind``: the kind's defaults first, then log-uniform draws.

    Args:
        b_w_max: upper end of the turn bound b_w [rad/s] (``neurotrack tune``: the
            rover's yaw-rate limit).

    Raises:
        ValueError: unknown kind, n < 1, or b_w_max below the range's low end.
    """
    if kind not in GAIN_SPACES:
        raise ValueError(f"unknown tuning kind {kind!r}; valid kinds: {', '.join(TUNE_KINDS)}")
    if n < 1:
        raise ValueError(f"need at least one gain set, got {n}")
    defaults = getattr(make_tracker(kind), "params")  # noqa: B009 (not on the Protocol)
    out: dict[str, FloatArray] = {}
    for name, (low, top) in GAIN_SPACES[kind].items():
        high = min(top, b_w_max) if name == "b_w" else top
        if high < low:
            raise ValueError(f"the largest turn bound b_w, {b_w_max:g} rad/s, is below the "
                             f"range's {low:g} rad/s")
        draws = np.exp(rng.uniform(math.log(low), math.log(high), n))
        draws[0] = min(float(getattr(defaults, name)), high)
        out[name] = round_sig(draws)
    if "b" in out:
        out["d"] = out["b"].copy()
    return {name: out[name] for name in tracker_gains(kind)}


def _runs_of(setup: TuneSetup, i: int, n: int) -> tuple[NDArray[np.float64], int]:
    starts = np.array([[p.x, p.y, p.theta] for p in setup.starts[i]])
    return np.tile(starts, (n, 1)), len(setup.starts[i])


def total_steps(setup: TuneSetup, n: int) -> int:
    """Robot-steps one kind's evaluation simulates (for progress)."""
    steps = [math.ceil(m.duration_s / setup.dt_s - 1e-9) + 1 for m in setup.missions]
    return sum(s * n * len(st) for s, st in zip(steps, setup.starts, strict=True))


def evaluate(kind: BatchKind, gains: dict[str, FloatArray], setup: TuneSetup,
             progress: Progress | None = None, done: int = 0) -> Scores:
    """Run every gain set from every start of every mission; aggregate per gain set.

    Args:
        progress: called with (robot-steps done, in all) after every batch step,
            counting from ``done``.
    """
    n = next(iter(gains.values())).shape[0]
    total = done + total_steps(setup, n)
    settle, rms, dv, dw, wmax = ([] for _ in range(5))
    for i, mission in enumerate(setup.missions):
        starts, per = _runs_of(setup, i, n)
        params = BATCH_KINDS[kind](**{k: np.repeat(v, per) for k, v in gains.items()})
        base = done

        def step(k: int, _n: int, base: int = base, robots: int = n * per) -> None:
            if progress is not None:
                progress(base + (k + 1) * robots, total)

        res = run_batch(kind, params, mission.reference, setup.rover, starts,
                        setup.dt_s, mission.duration_s, sensor=setup.sensor,
                        settle_band_m=setup.band_m, on_step=step)
        done += (math.ceil(mission.duration_s / setup.dt_s - 1e-9) + 1) * n * per
        settle.append(res.settle_time_s.reshape(n, per))
        rms.append(res.rms_pos_error_m.reshape(n, per))
        dv.append(np.maximum(res.max_abs_dv_dt, np.abs(res.v_cmd_0) / setup.dt_s).reshape(n, per))
        dw.append(np.maximum(res.max_abs_dw_dt, np.abs(res.w_cmd_0) / setup.dt_s).reshape(n, per))
        wmax.append(res.max_abs_w_cmd.reshape(n, per))
    return _scores(kind, gains, setup, *(np.hstack(x) for x in (settle, rms, dv, dw, wmax)))


def _scores(kind: str, gains: dict[str, FloatArray], setup: TuneSetup, settle: FloatArray,
            rms: FloatArray, dv: FloatArray, dw: FloatArray, wmax: FloatArray) -> Scores:
    unsettled = np.sum(np.isnan(settle), axis=1)
    lim = setup.rover.limits
    feasible = (unsettled == 0) & (np.max(dv, axis=1) <= lim.max_accel_mps2) & (
        np.max(dw, axis=1) <= lim.max_yaw_accel_rad_s2)
    if kind == "neural_bounded":
        vmax = max(m.max_speed_mps for m in setup.missions)
        feasible &= gains["a_w"] * gains["k3"] > gains["k2"] * vmax
    mean_settle = np.mean(settle, axis=1)  # NaN if any run ends outside the band
    return Scores(kind, gains, mean_settle, unsettled, np.max(dv, axis=1), np.max(dw, axis=1),
                  np.max(wmax, axis=1), np.mean(rms, axis=1), feasible)


def excess(scores: Scores, rover: RoverParams) -> FloatArray:
    """How far each set's command rates exceed the rover's limits (0 = within)."""
    lim = rover.limits
    over_v = np.maximum(scores.max_dv_dt / lim.max_accel_mps2 - 1.0, 0.0)
    over_w = np.maximum(scores.max_dw_dt / lim.max_yaw_accel_rad_s2 - 1.0, 0.0)
    out: FloatArray = over_v + over_w
    return out


OBJECTIVES: tuple[str, ...] = ("rms", "settle")


def ranking(scores: Scores, rover: RoverParams, objective: str = "rms") -> NDArray[np.int64]:
    """All gain sets, best first: feasible ones by the objective (``rms``: mean RMS
    error, then settle time; ``settle``: mean settle time, then RMS), then the rest by
    closeness to feasible (fewest unsettled runs, smallest excess over the limits).

    Raises:
        ValueError: an unknown objective.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; valid: {', '.join(OBJECTIVES)}")
    settle = np.where(np.isnan(scores.settle_s), math.inf, scores.settle_s)
    primary, secondary = ((scores.rms_m, settle) if objective == "rms"
                          else (settle, scores.rms_m))
    infeasible = (~scores.feasible).astype(np.int64)
    over = np.where(scores.feasible, 0.0, excess(scores, rover))
    unsettled = np.where(scores.feasible, 0, scores.unsettled)
    order: NDArray[np.int64] = np.lexsort((secondary, primary, over, unsettled, infeasible))
    return order


def best_index(scores: Scores, rover: RoverParams, objective: str = "rms") -> TuneResult:
    """The best gain set by :func:`ranking`, and whether it is feasible."""
    best = int(ranking(scores, rover, objective)[0])
    return TuneResult(scores, best, bool(scores.feasible[best]))


def refine_gains(kind: str, scores: Scores, order: NDArray[np.int64], n: int,
                 rng: np.random.Generator, b_w_max: float = math.inf, top: int = 10,
                 spread: float = 0.25) -> dict[str, FloatArray]:
    """``n`` new gain sets around the ``top`` first of ``order``: each gain of a parent
    times exp(N(0, spread)), kept inside :data:`GAIN_SPACES` (d follows b)."""
    parents = order[np.arange(n) % min(top, order.shape[0])]
    out: dict[str, FloatArray] = {}
    for name, (low, top_value) in GAIN_SPACES[kind].items():
        high = min(top_value, b_w_max) if name == "b_w" else top_value
        moved = scores.gains[name][parents] * np.exp(rng.normal(0.0, spread, n))
        out[name] = round_sig(np.clip(moved, low, high))
    if "b" in out:
        out["d"] = out["b"].copy()
    return {name: out[name] for name in scores.gains}


def merge(a: Scores, b: Scores) -> Scores:
    """The gain sets of two evaluations of one kind, as one."""
    def cat(x: NDArray[np.generic], y: NDArray[np.generic]) -> Any:
        return np.concatenate([x, y])
    return Scores(a.kind, {k: cat(v, b.gains[k]) for k, v in a.gains.items()},
                  cat(a.settle_s, b.settle_s), cat(a.unsettled, b.unsettled),
                  cat(a.max_dv_dt, b.max_dv_dt), cat(a.max_dw_dt, b.max_dw_dt),
                  cat(a.max_w, b.max_w), cat(a.rms_m, b.rms_m), cat(a.feasible, b.feasible))


def pareto_front(x: FloatArray, y: FloatArray) -> NDArray[np.int64]:
    """Indices of the points no other point beats in both x and y (smaller is better),
    ordered by x; NaN points are never on it."""
    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    front: list[int] = []
    best_y = math.inf
    for i in ok[np.lexsort((y[ok], x[ok]))]:
        if y[i] < best_y:
            front.append(int(i))
            best_y = float(y[i])
    return np.array(front, dtype=np.int64)


def start_poses(nominal: Pose, count: int, offset_m: float, heading_rad: float,
                rng: np.random.Generator) -> tuple[Pose, ...]:
    """``count`` starts: ``nominal``, then uniform offsets within +-offset_m in x and y
    and +-heading_rad in heading."""
    out = [nominal]
    for _ in range(count - 1):
        dx, dy = rng.uniform(-offset_m, offset_m, 2)
        out.append(Pose(nominal.x + float(dx), nominal.y + float(dy),
                        nominal.theta + float(rng.uniform(-heading_rad, heading_rad))))
    return tuple(out)
