"""neurotrack.tuning: gain draws, scores that equal the scalar closed loop, the objective."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from neurotrack.batch import PoseSensor
from neurotrack.closedloop import run_closed_loop
from neurotrack.controllers import NeuralBoundedParams, make_tracker, tracker_gains
from neurotrack.geometry import Pose
from neurotrack.reference import LineReference
from neurotrack.rover import RoverLimits, RoverParams
from neurotrack.tuning import (
    GAIN_SPACES,
    TUNE_KINDS,
    Mission,
    Scores,
    TuneSetup,
    best_index,
    evaluate,
    merge,
    pareto_front,
    ranking,
    refine_gains,
    round_sig,
    sample_gains,
    start_poses,
)

ROVER = RoverParams(lag_k=5.0, limits=RoverLimits(1.5, 1.0, 2.0, 4.0))
LINE = Mission("line", LineReference(Pose(0.0, 0.0, 0.0), 0.8), Pose(0.0, -0.5, 0.0), 8.0, 0.8)


@pytest.mark.parametrize("kind", TUNE_KINDS)
def test_draws_start_with_the_defaults_and_stay_in_their_ranges(kind: str) -> None:
    gains = sample_gains(kind, 50, np.random.default_rng(3), b_w_max=1.5)
    assert tuple(gains) == tracker_gains(kind)
    defaults = getattr(make_tracker(kind), "params")  # noqa: B009
    for name, (low, top) in GAIN_SPACES[kind].items():
        high = min(top, 1.5) if name == "b_w" else top
        assert np.all((gains[name] >= low) & (gains[name] <= high)), name
        assert gains[name][0] == min(getattr(defaults, name), high)
    if "b" in gains:
        assert np.array_equal(gains["b"], gains["d"])
    again = sample_gains(kind, 50, np.random.default_rng(3), b_w_max=1.5)
    assert all(np.array_equal(gains[k], again[k]) for k in gains)


def test_draws_are_rounded_to_what_a_config_file_holds() -> None:
    assert list(round_sig(np.array([1.23456, 0.0098765, 123456.0]))) == [1.23, 0.00988, 123000.0]
    gains = sample_gains("neural", 20, np.random.default_rng(0))
    assert all(float(f"{v:.3g}") == v for v in gains["k2"])


@pytest.mark.parametrize(("call", "match"), [
    (lambda: sample_gains("pid", 3, np.random.default_rng(0)), "unknown tuning kind"),
    (lambda: sample_gains("neural", 0, np.random.default_rng(0)), "at least one"),
    (lambda: sample_gains("neural_bounded", 3, np.random.default_rng(0), b_w_max=0.1),
     "largest turn bound"),
])
def test_bad_draw_requests_are_named(call: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()  # type: ignore[operator]


def _setup(sensor: PoseSensor | None = None) -> TuneSetup:
    starts = start_poses(LINE.start, 3, 0.5, 0.3, np.random.default_rng(2))
    return TuneSetup(ROVER, sensor or PoseSensor(), 0.02, (LINE,), (starts,), 0.05)


def test_the_scores_are_the_scalar_closed_loops_metrics_counting_the_step_from_rest() -> None:
    setup = _setup()
    gains = {"c1": np.array([0.5, 4.0]), "c2": np.array([2.0, 3.0]),
             "c3": np.array([2.0, 2.0]), "tau_s": np.array([0.5, 0.1])}
    scores = evaluate("backstepping", gains, setup)
    for i in range(2):
        runs = [run_closed_loop(make_tracker("backstepping", **scores.gains_of(i)),
                                LINE.reference, ROVER, start, 0.02, LINE.duration_s).metrics()
                for start in setup.starts[0]]
        settle = [m.settle_time_s for m in runs]
        expected = math.nan if None in settle else float(np.mean(settle))  # type: ignore[arg-type]
        assert scores.settle_s[i] == pytest.approx(expected, nan_ok=True, abs=1e-9)
        assert scores.rms_m[i] == pytest.approx(np.mean([m.rms_pos_error_m for m in runs]))
        dv = max(max(m.max_abs_dv_dt, abs(m.v_cmd_0) / 0.02) for m in runs)
        assert scores.max_dv_dt[i] == pytest.approx(dv, rel=1e-9)
        assert scores.unsettled[i] == settle.count(None)
    # c1 eD(0) jumps v from rest: 4 m/s^2 x 0.5 m / 0.02 s is far above the 1 m/s^2 limit.
    assert not scores.feasible[1]


def test_progress_counts_every_robot_step_once() -> None:
    seen: list[tuple[int, int]] = []
    evaluate("neural", sample_gains("neural", 2, np.random.default_rng(0)), _setup(),
             lambda done, total: seen.append((done, total)))
    assert seen[-1][0] == seen[-1][1] == 2 * 3 * (round(8.0 / 0.02) + 1)
    assert all(b[0] > a[0] for a, b in itertools.pairwise(seen))


def test_a_slow_turn_neuron_is_infeasible_even_when_it_settles() -> None:
    # Aw k3 = 1 x 1 < k2 vd = 5 x 0.8: the linearised loop is unstable (docs/PAPER.md).
    slow = NeuralBoundedParams(k2=5.0, k3=1.0, a_w=1.0, b_w=1.0)
    gains = {f: np.array([getattr(slow, f)]) for f in tracker_gains("neural_bounded")}
    assert not evaluate("neural_bounded", gains, _setup()).feasible[0]


def _scores(settle: list[float], rms: list[float], dv: list[float],
            unsettled: list[int]) -> Scores:
    n = len(settle)
    return Scores("neural", {"k2": np.arange(n, dtype=float)}, np.array(settle),
                  np.array(unsettled), np.array(dv), np.zeros(n), np.zeros(n), np.array(rms),
                  np.array([u == 0 and d <= 1.0 for u, d in zip(unsettled, dv, strict=True)]))


def test_feasible_sets_come_first_by_the_objective_then_the_closest_to_feasible() -> None:
    #   set:       0     1     2      3      4
    s = _scores([5.0, 3.0, 2.0, math.nan, 4.0], [0.2, 0.3, 0.1, 0.05, 0.25],
                [0.5, 0.9, 9.0, 0.2, 1.5], [0, 0, 0, 1, 0])
    assert list(ranking(s, ROVER, "rms")) == [0, 1, 4, 2, 3]
    assert list(ranking(s, ROVER, "settle")) == [1, 0, 4, 2, 3]
    best = best_index(s, ROVER, "settle")
    assert (best.best, best.feasible) == (1, True)
    none = _scores([2.0, math.nan], [0.1, 0.1], [3.0, 0.1], [0, 2])
    assert (best_index(none, ROVER).best, best_index(none, ROVER).feasible) == (0, False)
    with pytest.raises(ValueError, match="unknown objective"):
        ranking(s, ROVER, "fastest")


def test_refined_draws_stay_near_the_best_sets_and_inside_the_ranges() -> None:
    s = _scores([5.0, 3.0], [0.2, 0.3], [0.5, 0.9], [0, 0])
    s = Scores("neural", {k: np.array([v, v]) for k, v in
                          {"a": 1.0, "b": 2.0, "d": 2.0, "k2": 19.0, "k3": 3.0,
                           "tau_s": 0.5}.items()},
               s.settle_s, s.unsettled, s.max_dv_dt, s.max_dw_dt, s.max_w, s.rms_m, s.feasible)
    new = refine_gains("neural", s, ranking(s, ROVER), 200, np.random.default_rng(1))
    assert np.all(new["k2"] <= 20.0)  # the range's top, though the parent is at 19
    assert np.array_equal(new["b"], new["d"])
    assert 0.5 < float(np.median(new["a"])) < 2.0
    assert merge(s, s).n == 4


def test_the_pareto_front_keeps_only_the_undominated_points() -> None:
    x = np.array([1.0, 2.0, 3.0, 0.5, 2.5, math.nan])
    y = np.array([5.0, 3.0, 1.0, 9.0, 4.0, 0.0])
    assert list(pareto_front(x, y)) == [3, 0, 1, 2]


def test_starts_are_the_nominal_one_then_offsets_within_bounds() -> None:
    nominal = Pose(1.0, 2.0, 0.5)
    starts = start_poses(nominal, 20, 0.4, 0.2, np.random.default_rng(5))
    assert starts[0] == nominal
    assert len(starts) == 20
    assert all(abs(p.x - 1.0) <= 0.4 and abs(p.y - 2.0) <= 0.4 and abs(p.theta - 0.5) <= 0.2
               for p in starts)
