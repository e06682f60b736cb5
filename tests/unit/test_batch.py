"""The vectorised path gives the scalar path's numbers (to 1e-12)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.batch import (
    RESYNC_STEPS,
    BatchBacksteppingParams,
    BatchNeuralBoundedParams,
    BatchNeuralParams,
    BatchRoverState,
    PoseSensor,
    batch_backstepping_step,
    batch_neural_bounded_step,
    batch_neural_step,
    batch_step_rover,
    run_batch,
)
from neurotrack.closedloop import run_closed_loop
from neurotrack.controllers import (
    BacksteppingParams,
    BacksteppingTracker,
    NeuralBoundedParams,
    NeuralBoundedTracker,
    NeuralParams,
    NeuralTracker,
    Tracker,
)
from neurotrack.geometry import Command, DesiredState, Pose, wrap_angle
from neurotrack.reference import CircleReference, LineReference
from neurotrack.rover import RoverLimits, RoverParams, RoverState, step_rover

TOL = 1e-12
STARTS = np.array([[0.0, -0.6, 0.0], [0.5, 0.2, 1.0], [-2.0, 3.0, -2.5], [1.0, 0.0, 3.1]])
ROVERS = {
    "ideal": RoverParams(),
    "lag-limited": RoverParams(lag_k=5.0, limits=RoverLimits(max_speed_mps=2.0,
                                                             max_accel_mps2=3.0,
                                                             max_yaw_accel_rad_s2=20.0)),
}


def _assert_same_run(result: object, i: int, traj: object) -> None:
    from neurotrack.batch import BatchResult
    from neurotrack.closedloop import Trajectory
    assert isinstance(result, BatchResult)
    assert isinstance(traj, Trajectory)
    m = traj.metrics()
    assert result.final.x[i] == pytest.approx(traj.pose[-1, 0], abs=TOL)
    assert result.final.y[i] == pytest.approx(traj.pose[-1, 1], abs=TOL)
    assert wrap_angle(float(result.final.theta[i]) - traj.pose[-1, 2]) == pytest.approx(0, abs=TOL)
    assert result.final.v[i] == pytest.approx(traj.velocity[-1, 0], abs=TOL)
    assert result.final_pos_error_m[i] == pytest.approx(m.final_pos_error_m, abs=TOL)
    assert result.rms_pos_error_m[i] == pytest.approx(m.rms_pos_error_m, abs=TOL)
    assert result.max_pos_error_m[i] == pytest.approx(m.max_pos_error_m, abs=TOL)
    assert result.v_cmd_0[i] == pytest.approx(m.v_cmd_0, abs=TOL)
    assert result.w_cmd_0[i] == pytest.approx(m.w_cmd_0, abs=TOL)
    assert result.max_abs_v_cmd[i] == pytest.approx(m.max_abs_v_cmd, abs=TOL)
    assert result.max_abs_w_cmd[i] == pytest.approx(m.max_abs_w_cmd, abs=TOL)
    assert result.max_abs_dv_dt[i] == pytest.approx(m.max_abs_dv_dt, rel=TOL, abs=TOL)
    assert result.max_abs_dw_dt[i] == pytest.approx(m.max_abs_dw_dt, rel=TOL, abs=TOL)
    if m.settle_time_s is None:
        assert math.isnan(result.settle_time_s[i])
    else:
        assert result.settle_time_s[i] == pytest.approx(m.settle_time_s, abs=TOL)


@pytest.mark.parametrize("rover", list(ROVERS), ids=list(ROVERS))
def test_batch_neural_run_with_per_robot_gains_equals_the_scalar_runs(rover: str) -> None:
    k2 = np.array([2.0, 5.0, 1.0, 3.0])
    tau = np.array([0.05, 0.5, 0.0, 0.2])
    params = BatchNeuralParams(a=5.0, b=3.0, d=3.0, k2=k2, k3=4.0, tau_s=tau)
    ref = CircleReference((0.0, 0.0), 1.0, 1.0)
    result = run_batch("neural", params, ref, ROVERS[rover], STARTS, 0.01, 10.0)
    for i, start in enumerate(STARTS):
        tracker = NeuralTracker(NeuralParams(k2=float(k2[i]), k3=4.0, tau_s=float(tau[i])))
        _assert_same_run(result, i, run_closed_loop(tracker, ref, ROVERS[rover],
                                                    Pose(*start), 0.01, 10.0))


@pytest.mark.parametrize("rover", list(ROVERS), ids=list(ROVERS))
def test_batch_bounded_turn_run_with_per_robot_gains_equals_the_scalar_runs(rover: str) -> None:
    a_w = np.array([10.0, 3.0, 20.0, 6.0])
    b_w = np.array([10.0, 1.5, 4.0, 8.0])
    params = BatchNeuralBoundedParams(a=5.0, b=3.0, d=3.0, k2=2.0, k3=4.0, a_w=a_w, b_w=b_w,
                                      tau_s=0.05)
    ref = CircleReference((0.0, 0.0), 1.0, 1.0)
    result = run_batch("neural_bounded", params, ref, ROVERS[rover], STARTS, 0.01, 10.0)
    for i, start in enumerate(STARTS):
        tracker = NeuralBoundedTracker(NeuralBoundedParams(
            k2=2.0, k3=4.0, a_w=float(a_w[i]), b_w=float(b_w[i]), tau_s=0.05))
        _assert_same_run(result, i, run_closed_loop(tracker, ref, ROVERS[rover],
                                                    Pose(*start), 0.01, 10.0))


@pytest.mark.parametrize("rover", list(ROVERS), ids=list(ROVERS))
def test_batch_backstepping_run_equals_the_scalar_runs(rover: str) -> None:
    c1 = np.array([10.0, 2.0, 5.0, 1.0])
    params = BatchBacksteppingParams(c1=c1, c2=2.0, c3=4.0, tau_s=0.05)
    ref = LineReference(Pose(0.0, 5.0, 0.3), 1.0)
    result = run_batch("backstepping", params, ref, ROVERS[rover], STARTS, 0.01, 8.0)
    for i, start in enumerate(STARTS):
        tracker = BacksteppingTracker(BacksteppingParams(c1=float(c1[i]), tau_s=0.05))
        _assert_same_run(result, i, run_closed_loop(tracker, ref, ROVERS[rover],
                                                    Pose(*start), 0.01, 8.0))


def test_a_run_much_longer_than_the_resync_period_still_matches() -> None:
    assert 50 * RESYNC_STEPS < 60.0 / 0.02
    ref = CircleReference((0.0, 0.0), 2.0, 1.5, direction="cw")
    result = run_batch("neural", BatchNeuralParams.of(NeuralParams()), ref, RoverParams(),
                       STARTS, 0.02, 60.0)
    for i, start in enumerate(STARTS):
        _assert_same_run(result, i, run_closed_loop(NeuralTracker(), ref, RoverParams(),
                                                    Pose(*start), 0.02, 60.0))


poses = st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-10, 10))


@given(
    robots=st.lists(poses, min_size=1, max_size=8),
    vs=st.floats(-3.0, 3.0), t_s=st.floats(0.0, 5.0),
    desired=st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-10, 10),
                      st.floats(0, 5), st.floats(-5, 5)),
    dt=st.floats(1e-3, 1.0), a=st.sampled_from([0.0, 5.0]),
)
@settings(max_examples=200, deadline=None)
def test_one_batch_controller_step_equals_the_scalar_step(
    robots: list[tuple[float, float, float]], vs: float, t_s: float,
    desired: tuple[float, float, float, float, float], dt: float, a: float,
) -> None:
    d = DesiredState(*desired)
    s = BatchRoverState.at_rest(np.array(robots))
    params = NeuralParams(a=a, tau_s=0.5)
    v, w, vs_next = batch_neural_step(BatchNeuralParams.of(params), np.full(len(robots), vs),
                                      t_s, s, d, dt)
    bv, bw = batch_backstepping_step(BatchBacksteppingParams.of(BacksteppingParams()), t_s,
                                     s, d, dt)
    for i, (x, y, th) in enumerate(robots):
        tracker = NeuralTracker(params)
        tracker._vs, tracker._t_s = vs, t_s  # start the scalar tracker in the same state
        cmd = tracker.step(Pose(x, y, th), d, dt)
        scale = 1.0 + abs(cmd.w)
        assert (v[i], w[i]) == pytest.approx((cmd.v, cmd.w), abs=TOL * scale)
        assert vs_next[i] == pytest.approx(tracker.state.vs, abs=TOL)
        back = BacksteppingTracker()
        back._t_s = t_s
        bcmd = back.step(Pose(x, y, th), d, dt)
        assert (bv[i], bw[i]) == pytest.approx((bcmd.v, bcmd.w), abs=TOL * (1 + abs(bcmd.v)))


@given(
    states=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-4, 4),
                              st.floats(-2, 2), st.floats(-3, 3)), min_size=1, max_size=8),
    cmds=st.lists(st.tuples(st.floats(-3, 3), st.floats(-300, 300)), min_size=8, max_size=8),
    dt=st.floats(1e-3, 0.2), rover=st.sampled_from(list(ROVERS)),
)
@settings(max_examples=200, deadline=None)
def test_one_batch_plant_step_equals_the_scalar_step_including_fast_turns(
    states: list[tuple[float, float, float, float, float]],
    cmds: list[tuple[float, float]], dt: float, rover: str,
) -> None:
    n = len(states)
    arr = np.array(states)
    th = arr[:, 2]
    s = BatchRoverState(arr[:, 0].copy(), arr[:, 1].copy(), th.copy(), arr[:, 3].copy(),
                        arr[:, 4].copy(), np.cos(th), np.sin(th))
    cv = np.array([c[0] for c in cmds[:n]])
    cw = np.array([c[1] for c in cmds[:n]])  # |w dt / 2| up to 30 rad: the fallback path
    out = batch_step_rover(ROVERS[rover], s, cv, cw, dt)
    for i in range(n):
        ref = step_rover(ROVERS[rover], RoverState(*states[i]), Command(cv[i], cw[i]), dt)
        assert (out.x[i], out.y[i]) == pytest.approx((ref.x, ref.y), abs=TOL)
        assert wrap_angle(float(out.theta[i]) - ref.theta) == pytest.approx(0.0, abs=TOL)
        assert (out.v[i], out.w[i]) == pytest.approx((ref.v, ref.w), abs=TOL)
        assert out.cos_theta[i] == pytest.approx(math.cos(ref.theta), abs=TOL)
    assert np.array_equal(s.x, arr[:, 0])  # the input state is not modified


@given(
    robots=st.lists(poses, min_size=1, max_size=8),
    vs=st.floats(-3.0, 3.0), ws=st.floats(-2.0, 2.0), t_s=st.floats(0.0, 5.0),
    desired=st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-10, 10),
                      st.floats(0, 5), st.floats(-5, 5)),
    dt=st.floats(1e-3, 1.0),
)
@settings(max_examples=200, deadline=None)
def test_one_batch_bounded_turn_step_equals_the_scalar_step(
    robots: list[tuple[float, float, float]], vs: float, ws: float, t_s: float,
    desired: tuple[float, float, float, float, float], dt: float,
) -> None:
    d = DesiredState(*desired)
    s = BatchRoverState.at_rest(np.array(robots))
    params = NeuralBoundedParams(a_w=7.0, b_w=2.0, tau_s=0.5)
    v, w, vs_next, ws_next = batch_neural_bounded_step(
        BatchNeuralBoundedParams.of(params), np.full(len(robots), vs), np.full(len(robots), ws),
        t_s, s, d, dt)
    for i, (x, y, th) in enumerate(robots):
        tracker = NeuralBoundedTracker(params)
        tracker._vs, tracker._ws, tracker._t_s = vs, ws, t_s  # the same state
        cmd = tracker.step(Pose(x, y, th), d, dt)
        assert (v[i], w[i]) == pytest.approx((cmd.v, cmd.w), abs=TOL)
        assert vs_next[i] == pytest.approx(tracker.state.vs, abs=TOL)
        assert ws_next[i] == pytest.approx(tracker.state.ws, abs=TOL)


def test_a_batch_far_off_saturates_the_turn_neuron_instead_of_overflowing() -> None:
    s = BatchRoverState.at_rest([[0.0, -1e300, 0.0], [0.0, 0.0, 0.0]])
    p = BatchNeuralBoundedParams.of(NeuralBoundedParams(b_w=2.0, tau_s=0.0))
    _, _, _, ws = batch_neural_bounded_step(p, np.zeros(2), np.zeros(2), 0.0, s,
                                            DesiredState(0.0, 1e300, 0.0, 1e10, 0.0), 1.0)
    assert ws[0] == 2.0
    assert math.isfinite(ws[1])


def _held_pose_run(tracker: Tracker, ref: CircleReference, start: Pose, dt: float,
                   duration_s: float, every: int) -> float:
    """The scalar loop with the pose the tracker sees refreshed every ``every`` steps."""
    from neurotrack.rover import RoverState as State
    state, seen = State(start.x, start.y, start.theta), start
    for k in range(round(duration_s / dt) + 1):
        if k % every == 0:
            seen = Pose(state.x, state.y, state.theta)
        cmd = tracker.step(seen, ref.sample(k * dt), dt)
        if k < round(duration_s / dt):
            state = step_rover(RoverParams(), state, cmd, dt)
    d = ref.sample(duration_s)
    return math.hypot(d.x - state.x, d.y - state.y)


def test_a_slow_pose_rate_holds_the_last_pose_as_a_scalar_loop_does() -> None:
    ref = CircleReference((0.0, 0.0), 1.0, 1.0)
    sensor = PoseSensor(rate_hz=10.0)  # dt 0.01 s: a new pose every 10th period
    result = run_batch("neural", BatchNeuralParams.of(NeuralParams(k2=2.0, k3=4.0)), ref,
                       RoverParams(), STARTS, 0.01, 5.0, sensor=sensor)
    for i, start in enumerate(STARTS):
        final = _held_pose_run(NeuralTracker(NeuralParams(k2=2.0, k3=4.0)), ref, Pose(*start),
                               0.01, 5.0, 10)
        assert result.final_pos_error_m[i] == pytest.approx(final, abs=1e-9)


def test_pose_noise_has_the_configured_spread_and_a_seed_reproduces_it() -> None:
    s = BatchRoverState.at_rest(np.zeros((100_000, 3)))
    sensor = PoseSensor(noise_xy_m=0.05, noise_theta_rad=0.02, seed=3)
    seen = sensor.measure(s, np.random.default_rng(sensor.seed))
    assert np.std(seen.x) == pytest.approx(0.05, rel=0.02)
    assert np.std(seen.theta) == pytest.approx(0.02, rel=0.02)
    assert np.allclose(seen.cos_theta, np.cos(seen.theta))
    again = sensor.measure(s, np.random.default_rng(sensor.seed))
    assert np.array_equal(seen.y, again.y)
    ref = LineReference(Pose(0.0, 0.0, 0.0), 1.0)
    params = BatchNeuralParams.of(NeuralParams())
    noisy = run_batch("neural", params, ref, RoverParams(), STARTS, 0.01, 2.0,
                      sensor=PoseSensor(noise_xy_m=0.05, seed=1))
    clean = run_batch("neural", params, ref, RoverParams(), STARTS, 0.01, 2.0)
    assert not np.allclose(noisy.final.x, clean.final.x)


def test_zero_decay_holds_the_neuron_state_at_zero_error_as_the_scalar_does() -> None:
    s = BatchRoverState.at_rest([[0.0, 0.0, 0.0]])
    _, _, vs = batch_neural_step(BatchNeuralParams.of(NeuralParams(a=0.0)), np.array([1.5]),
                                 0.0, s, DesiredState(0.0, 0.0, 0.0, 1.0, 0.0), 0.1)
    assert vs[0] == 1.5


@pytest.mark.parametrize(
    ("build", "match"),
    [(lambda: BatchNeuralParams(a=5.0, b=3.0, d=3.0, k2=[1.0, -1.0], k3=2.0, tau_s=0.5),
      r"k2\[1\] must be finite and > 0"),
     (lambda: BatchNeuralParams(a=5.0, b=3.0, d=2.0, k2=5.0, k3=2.0, tau_s=0.5),
      "b and d must be equal"),
     (lambda: BatchBacksteppingParams(c1=1.0, c2=2.0, c3=3.0, tau_s=[[0.1]]), "1-D array"),
     (lambda: BatchRoverState.at_rest([[0.0, 0.0]]), r"shape \(N, 3\)"),
     (lambda: BatchRoverState.at_rest([[0.0, 0.0, 0.0], [1.0, math.nan, 0.0]]),
      r"poses\[1\] is not finite")],
)
def test_bad_batch_inputs_are_named(build: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build()  # type: ignore[operator]


def test_a_gain_array_of_the_wrong_length_is_rejected() -> None:
    params = BatchNeuralParams(a=5.0, b=3.0, d=3.0, k2=[1.0, 2.0], k3=2.0, tau_s=0.5)
    with pytest.raises(ValueError, match="gain k2 has 2 values for 4 robots"):
        run_batch("neural", params, LineReference(Pose(0, 0, 0), 1.0), RoverParams(), STARTS,
                  0.01, 1.0)


def test_an_unknown_batch_kind_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="valid kinds: neural, neural_bounded, backstepping"):
        run_batch("pid", BatchNeuralParams.of(NeuralParams()),  # type: ignore[arg-type]
                  LineReference(Pose(0, 0, 0), 1.0), RoverParams(), STARTS, 0.01, 1.0)


def test_the_kind_must_match_the_params() -> None:
    with pytest.raises(ValueError, match="needs BatchBacksteppingParams"):
        run_batch("backstepping", BatchNeuralParams.of(NeuralParams()),
                  LineReference(Pose(0, 0, 0), 1.0), RoverParams(), STARTS, 0.01, 1.0)
