"""The bounded-turn neural tracker (``neural_bounded``): its promises, one test each.

* |wc - r wd| <= Bw and |vc - r vd cos eth| <= B for any error (to 1 km), heading and
  period (1 ms to 0.5 s), with the error jumping every step;
* an error jump does not move wc in that period, and only a little in the next;
* it converges from 100 m and 180 degrees off on the ideal rover;
* the linearised loop is stable iff Aw k3 > k2 vd on the line (and the runs agree);
* on the paper's three runs no metric is more than 10 % worse than ``neural``'s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.sim.offline import path_reached_s
from neurotrack.sim.paper import paper_scenarios

from neurotrack.closedloop import run_closed_loop
from neurotrack.controllers import (
    NeuralBoundedParams,
    NeuralBoundedState,
    NeuralBoundedTracker,
    NeuralParams,
    make_tracker,
    neural_bounded_step,
    ramp_factor,
)
from neurotrack.geometry import DesiredState, Pose, tracking_error
from neurotrack.metrics import TrackingMetrics
from neurotrack.reference import CircleReference, LineReference, Reference
from neurotrack.rover import RoverParams
from neurotrack.stability import error_jacobian, spectral_abscissa, turn_lag_condition

DT = 0.01
gain = st.floats(0.05, 50.0)
km = st.floats(-1000.0, 1000.0)
heading = st.floats(-math.pi, math.pi)


@given(
    gains=st.tuples(gain, gain, gain, gain, gain, gain),
    errors=st.lists(st.tuples(km, km, heading, heading), min_size=1, max_size=12),
    vd=st.floats(0.0, 5.0), wd=st.floats(-3.0, 3.0), dt=st.floats(1e-3, 0.5),
    tau=st.sampled_from([0.0, 0.05, 0.5]),
)
@settings(max_examples=300, deadline=None)
def test_w_stays_within_b_w_of_the_ramped_wd_for_any_error_heading_and_period(
    gains: tuple[float, ...], errors: list[tuple[float, float, float, float]],
    vd: float, wd: float, dt: float, tau: float,
) -> None:
    a, b, k2, k3, a_w, b_w = gains
    tracker = NeuralBoundedTracker(NeuralBoundedParams(a, b, b, k2, k3, a_w, b_w, tau))
    for k, (dx, dy, thc, thd) in enumerate(errors):  # a new (jumped) error every step
        robot = Pose(0.0, 0.0, thc)
        cmd = tracker.step(robot, DesiredState(dx, dy, thd, vd, wd), dt)
        r = ramp_factor(k * dt, tau)
        e_th = tracking_error(robot, DesiredState(dx, dy, thd, vd, wd)).e_theta
        assert abs(cmd.w - r * wd) <= b_w * (1.0 + 1e-12)
        assert abs(cmd.w) <= abs(wd) + b_w * (1.0 + 1e-12)
        assert abs(cmd.v - r * vd * math.cos(e_th)) <= b * (1.0 + 1e-12)
        state = tracker.state
        assert -b_w <= state.ws <= b_w
        assert -b <= state.vs <= b


def _settled_on_line(tracker: NeuralBoundedTracker, steps: int) -> None:
    line = LineReference(Pose(0.0, 0.0, 0.0), 1.0)
    for k in range(steps):  # on the path, at the desired point: errors 0
        tracker.step(line.sample(k * DT).pose, line.sample(k * DT), DT)


def test_a_lateral_jump_does_not_move_w_in_its_period_and_little_in_the_next() -> None:
    #   desired:  ------------>   jumps 0.5 m left   ^ .........>
    #   robot:    ------------>   stays              ------------>
    p = NeuralBoundedParams(k2=5.0, k3=2.0, a_w=10.0, b_w=4.0, tau_s=0.0)
    tracker = NeuralBoundedTracker(p)
    _settled_on_line(tracker, 100)
    at = DesiredState(1.0, 0.0, 0.0, 1.0, 0.0)
    before = tracker.step(Pose(1.0, 0.0, 0.0), at, DT)
    jumped = DesiredState(1.01, 0.5, 0.0, 1.0, 0.0)
    first = tracker.step(Pose(1.01, 0.0, 0.0), jumped, DT)
    second = tracker.step(Pose(1.02, 0.0, 0.0), DesiredState(1.02, 0.5, 0.0, 1.0, 0.0), DT)
    assert first.w == pytest.approx(before.w, abs=1e-12)  # ws(t_k) has not seen the jump
    u = 1.0 * 5.0 * 0.5  # the paper's step in w: k2 vd eL = 2.5 rad/s
    q = p.a_w / p.b_w * u  # the turn neuron's input
    bound = -math.expm1(-(p.a_w + q) * DT) * u / (1.0 + u / p.b_w)
    assert abs(second.w - first.w) == pytest.approx(bound, rel=1e-9)
    assert bound < 0.1 * u
    paper = make_tracker("neural", k2=5.0, k3=2.0, tau_s=0.0)
    jump = paper.step(Pose(1.01, 0.0, 0.0), jumped, DT).w - paper.step(
        Pose(1.0, 0.0, 0.0), at, DT).w
    assert jump == pytest.approx(u, rel=1e-9)


@given(bearing=st.floats(-math.pi, math.pi))
@settings(max_examples=6, deadline=None)
@pytest.mark.parametrize(
    ("reference", "gains"),
    [(LineReference(Pose(0.0, 0.0, 0.0), 1.0), {"k2": 5.0, "k3": 2.0, "tau_s": 0.5}),
     (CircleReference((0.0, 0.0), 1.0, 1.0), {"k2": 2.0, "k3": 4.0, "tau_s": 0.05})],
    ids=["line", "circle"],
)
def test_it_converges_from_100_m_and_180_degrees_off_on_the_ideal_rover(
    reference: Reference, gains: dict[str, float], bearing: float,
) -> None:
    d = reference.sample(0.0)
    start = Pose(d.x + 100.0 * math.cos(bearing), d.y + 100.0 * math.sin(bearing),
                 d.theta + math.pi)
    run = run_closed_loop(make_tracker("neural_bounded", **gains), reference, RoverParams(),
                          start, 0.02, 150.0)
    assert run.pos_error_m[-1] < 0.01
    assert np.all(np.abs(run.command[:, 1] - run.desired[:, 4]) <= NeuralBoundedParams().b_w)


def test_the_paper_law_from_100_m_off_turns_hundreds_of_rad_s_where_the_bounded_one_does_not(
) -> None:
    line = LineReference(Pose(0.0, 5.0, 0.0), 1.0)
    start = Pose(-60.0, -75.0, 2.5)  # docs/scenarios/large_error.yaml
    paper = run_closed_loop(make_tracker("neural"), line, RoverParams(), start, DT, 30.0)
    bounded = run_closed_loop(make_tracker("neural_bounded"), line, RoverParams(), start, DT, 30.0)
    assert np.max(np.abs(paper.command[:, 1])) > 100.0
    assert np.max(np.abs(bounded.command[:, 1])) <= NeuralBoundedParams().b_w


def test_the_linearised_loop_on_the_line_is_stable_exactly_when_aw_k3_exceeds_k2_vd() -> None:
    # Line gains k2 = 5, k3 = 2, vd = 1: the threshold is Aw = k2 vd / k3 = 2.5 1/s.
    for a_w, stable in ((2.3, False), (2.7, True), (10.0, True)):
        p = NeuralBoundedParams(k2=5.0, k3=2.0, a_w=a_w, b_w=a_w)
        assert turn_lag_condition(p, 1.0) is stable
        assert (spectral_abscissa(p, 1.0, 0.0) < 0.0) is stable
        run = run_closed_loop(NeuralBoundedTracker(NeuralBoundedParams(
            k2=5.0, k3=2.0, a_w=a_w, b_w=a_w, tau_s=0.0)), LineReference(Pose(0, 0, 0), 1.0),
            RoverParams(), Pose(0.0, 0.05, 0.0), DT, 60.0)
        late = float(np.max(np.abs(run.error[-1000:, 1])))
        assert (late < 0.01) is stable, late  # 5 cm off: decays, or grows to a limit cycle
    assert spectral_abscissa(NeuralParams(k2=5.0, k3=2.0), 1.0, 0.0) < 0.0


@pytest.mark.parametrize("kind", ["neural", "neural_bounded"])
def test_the_jacobian_is_the_derivative_of_the_error_dynamics(kind: str) -> None:
    p = NeuralBoundedParams(a=5.0, b=3.0, d=3.0, k2=2.0, k3=4.0, a_w=7.0, b_w=6.0)
    params = p if kind == "neural_bounded" else NeuralParams(a=5.0, b=3.0, d=3.0, k2=2.0, k3=4.0)
    vd, wd = 1.2, 0.8

    def rhs(x: np.ndarray) -> np.ndarray:  # eq 4 + eq 9 (+ the turn neuron), written out
        e_d, e_l, e_th, vs = x[:4]
        u = vd * (p.k2 * e_l + p.k3 * math.sin(e_th))
        wc = wd + (x[4] if kind == "neural_bounded" else u)
        vc = vs + vd * math.cos(e_th)
        out = [wc * e_l - vc + vd * math.cos(e_th), -wc * e_d + vd * math.sin(e_th), wd - wc,
               -(p.a + abs(e_d)) * vs + p.b * e_d]
        if kind == "neural_bounded":
            q = p.a_w / p.b_w * u
            out.append(-(p.a_w + abs(q)) * x[4] + p.b_w * q)
        return np.array(out)

    n = 5 if kind == "neural_bounded" else 4
    h = 1e-7
    numeric = np.column_stack([(rhs(h * np.eye(n)[j]) - rhs(-h * np.eye(n)[j])) / (2 * h)
                               for j in range(n)])
    assert error_jacobian(params, vd, wd) == pytest.approx(numeric, abs=1e-6)


def test_the_default_gains_are_locally_stable_on_the_papers_line_and_circle() -> None:
    line = NeuralBoundedParams(k2=5.0, k3=2.0)
    circle = NeuralBoundedParams(k2=2.0, k3=4.0, tau_s=0.05)
    assert spectral_abscissa(line, 1.0, 0.0) < -0.5
    assert spectral_abscissa(circle, 1.0, 1.0) < -0.5


def test_the_pure_step_rejects_a_state_outside_the_neuron_bounds() -> None:
    p = NeuralBoundedParams()
    err = tracking_error(Pose(0.0, 0.0, 0.0), Pose(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="state out of range"):
        neural_bounded_step(p, NeuralBoundedState(ws=p.b_w * 1.01), err, 1.0, 0.0, DT)


def test_make_tracker_names_a_bad_turn_gain() -> None:
    with pytest.raises(ValueError, match="gain b_w must be > 0"):
        make_tracker("neural_bounded", b_w=0.0)


# The columns of `neurotrack paper` and of docs/PAPER.md's results table (larger = worse).
# (The final cross-track at 10 s is not among them: sub-millimetre on both, docs/PAPER.md.)
_WORSE_IF_LARGER = ("v_cmd_0", "max_abs_v_cmd", "max_abs_w_cmd", "max_abs_dv_dt",
                    "max_abs_dw_dt", "settle_time_s", "final_pos_error_m", "rms_pos_error_m",
                    "rms_cross_track_m")


def _values(m: TrackingMetrics, on_path_s: float | None) -> dict[str, float | None]:
    out: dict[str, float | None] = {key: getattr(m, key) for key in _WORSE_IF_LARGER}
    out["on_path_s"] = on_path_s
    return out


@pytest.mark.parametrize("name", ["straight", "circle", "circle_lag"])
def test_no_metric_of_the_papers_runs_is_more_than_10_percent_worse_than_neural(
    name: str,
) -> None:
    scenario = next(s for s in paper_scenarios() if s.name == name)
    assert scenario.controller == "neural"
    runs = {kind: run_closed_loop(make_tracker(kind, **dict(scenario.gains)),
                                  scenario.reference, scenario.rover, scenario.start,
                                  scenario.dt_s, scenario.duration_s)
            for kind in ("neural", "neural_bounded")}
    paper, bounded = (_values(r.metrics(), path_reached_s(r, 0.05)) for r in runs.values())
    for key, ref in paper.items():
        new = bounded[key]
        assert ref is not None  # every paper run settles and reaches the path
        assert new is not None, key
        assert new <= 1.1 * ref + 1e-12, (key, ref, new)
