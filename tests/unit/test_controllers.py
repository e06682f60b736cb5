"""The trackers: neural (eqs 9-11), neural_bounded, backstepping (eq 26), pure pursuit, and
the factory (the bounded kind's own claims: test_trackers_bounded.py)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.controllers import (
    TRACKER_KINDS,
    BacksteppingParams,
    NeuralBoundedParams,
    NeuralBoundedState,
    NeuralParams,
    NeuralState,
    NeuralTracker,
    PurePursuitParams,
    RampState,
    backstepping_step,
    make_tracker,
    neural_bounded_step,
    neural_law,
    neural_step,
    pure_pursuit_step,
    ramp_factor,
    tracker_gains,
)
from neurotrack.geometry import DesiredState, Pose, tracking_error
from neurotrack.neuron import shunting_zoh
from neurotrack.reference import CircleReference, LineReference

LINE_GAINS = {"a": 5.0, "b": 3.0, "d": 3.0, "k2": 5.0, "k3": 2.0, "tau_s": 0.5}
CIRCLE_GAINS = {"a": 5.0, "b": 3.0, "d": 3.0, "k2": 2.0, "k3": 4.0, "tau_s": 0.05}
DT = 0.01

finite_pos = st.floats(-1e7, 1e7)
any_heading = st.floats(-1e6, 1e6)


def test_neural_first_command_is_zero_at_the_paper_line_start() -> None:
    #   desired (0, 5, 0) ->        y = 5
    #   robot   (0, 3.2, 0) ->      1.8 m to the right of the path
    cmd = make_tracker("neural", **LINE_GAINS).step(
        Pose(0.0, 3.2, 0.0), LineReference(Pose(0.0, 5.0, 0.0), 1.0).sample(0.0), DT
    )
    assert (cmd.v, cmd.w) == (0.0, 0.0)


@pytest.mark.parametrize(
    "reference",
    [CircleReference((0.0, 0.0), 1.0, 1.0),                          # desired (1, 0, pi/2)
     CircleReference.from_start_pose(Pose(1.0, 0.0, 0.0), 1.0, 1.0)],  # literal (1, 0, 0)
    ids=["tangent", "literal"],
)
def test_neural_first_command_is_zero_at_the_paper_circle_start(
    reference: CircleReference,
) -> None:
    tracker = make_tracker("neural", **CIRCLE_GAINS)
    cmd = tracker.step(Pose(0.0, -0.6, 0.0), reference.sample(0.0), DT)
    assert (cmd.v, cmd.w) == (0.0, 0.0)


def test_backstepping_first_command_on_the_paper_circle_is_c1_times_ed() -> None:
    # eD = cos(0)(1 - 0) + sin(0)(0 + 0.6) = 1; the ramp makes vd(0) = 0: vc = c1 eD = 10.
    tracker = make_tracker("backstepping", c1=10.0, c2=2.0, c3=4.0, tau_s=0.05)
    cmd = tracker.step(Pose(0.0, -0.6, 0.0), CircleReference((0.0, 0.0), 1.0, 1.0).sample(0.0), DT)
    assert cmd.v == pytest.approx(10.0, abs=1e-12)
    assert cmd.w == 0.0


def test_neural_law_matches_eqs_10_and_11_by_hand() -> None:
    p = NeuralParams(a=5.0, b=3.0, d=3.0, k2=5.0, k3=2.0, tau_s=0.0)
    robot, desired = Pose(1.0, 2.0, 0.3), DesiredState(2.0, 2.5, 0.5, 0.8, 0.2)
    err = tracking_error(robot, desired)
    cmd, state = neural_step(p, NeuralState(vs=0.7, t_s=0.0), err, desired.v, desired.w, DT)
    assert cmd.v == pytest.approx(0.7 + 0.8 * math.cos(0.2), abs=1e-14)
    assert cmd.w == pytest.approx(0.2 + 5.0 * 0.8 * err.e_l + 2.0 * 0.8 * math.sin(0.2), abs=1e-14)
    assert state.vs == shunting_zoh(0.7, err.e_d, 5.0, 3.0, 3.0, DT)
    assert state.t_s == DT


def test_backstepping_law_matches_eq_26_by_hand() -> None:
    p = BacksteppingParams(c1=10.0, c2=2.0, c3=4.0, tau_s=0.0)
    robot, desired = Pose(-1.0, 0.5, -2.0), DesiredState(0.0, 0.0, 2.5, 1.0, -0.4)
    err = tracking_error(robot, desired)
    cmd, _ = backstepping_step(p, RampState(), err, desired.v, desired.w, DT)
    assert cmd.v == pytest.approx(10.0 * err.e_d + math.cos(err.e_theta), abs=1e-13)
    assert cmd.w == pytest.approx(-0.4 + 2.0 * err.e_l + 4.0 * math.sin(err.e_theta), abs=1e-13)


def test_the_ramp_scales_both_feedforward_velocities() -> None:
    p = NeuralParams(tau_s=0.5)
    t = 0.3
    r = 1.0 - math.exp(-t / 0.5)
    on_path = tracking_error(Pose(0.0, 0.0, 0.0), Pose(0.0, 0.0, 0.0))
    cmd, _ = neural_step(p, NeuralState(0.0, t), on_path, 2.0, 1.5, DT)
    assert cmd.v == pytest.approx(2.0 * r, rel=1e-14)
    assert cmd.w == pytest.approx(1.5 * r, rel=1e-14)
    assert ramp_factor(t, 0.0) == 1.0


@pytest.mark.parametrize("kind", TRACKER_KINDS)
def test_pure_steps_and_tracker_objects_give_the_same_commands(kind: str) -> None:
    tracker = make_tracker(kind, tau_s=0.2)
    step_fn: Any = {"neural": neural_step, "neural_bounded": neural_bounded_step,
                    "backstepping": backstepping_step, "pure_pursuit": pure_pursuit_step}[kind]
    params: Any = getattr(tracker, "params")  # noqa: B009
    state: Any = {"neural": NeuralState(), "neural_bounded": NeuralBoundedState()}.get(
        kind, RampState())
    robot = Pose(0.3, -0.2, 0.4)
    for k in range(20):
        desired = DesiredState(0.1 * k, 0.05 * k, 0.2, 1.0, 0.3)
        a = tracker.step(robot, desired, DT)
        b, state = step_fn(params, state, tracking_error(robot, desired), 1.0, 0.3, DT)
        assert (a.v, a.w) == pytest.approx((b.v, b.w), abs=1e-14)


@given(
    robots=st.lists(st.tuples(finite_pos, finite_pos, any_heading), min_size=1, max_size=30),
    desired=st.lists(
        st.tuples(finite_pos, finite_pos, any_heading, st.floats(0.0, 50.0), st.floats(-50, 50)),
        min_size=1, max_size=30),
    dt=st.floats(1e-3, 1.0),
    a=st.floats(0.0, 20.0), b=st.floats(0.1, 10.0),
)
@settings(max_examples=300, deadline=None)
def test_neural_commands_are_finite_and_v_is_bounded_by_v0_plus_b_for_any_input(
    robots: list[tuple[float, float, float]],
    desired: list[tuple[float, float, float, float, float]],
    dt: float, a: float, b: float,
) -> None:
    tracker = make_tracker("neural", a=a, b=b, d=b, tau_s=0.5)
    for k in range(max(len(robots), len(desired))):
        d = DesiredState(*desired[k % len(desired)])
        cmd = tracker.step(Pose(*robots[k % len(robots)]), d, dt)
        assert math.isfinite(cmd.v)
        assert math.isfinite(cmd.w)
        assert abs(cmd.v) <= d.v + b


def test_a_one_kilometre_error_gives_a_bounded_neural_speed_but_a_huge_backstepping_one() -> None:
    robot, desired = Pose(0.0, 0.0, 0.0), DesiredState(1000.0, 0.0, 0.0, 1.0, 0.0)
    neural = make_tracker("neural", tau_s=0.0)
    speeds = [neural.step(robot, desired, DT).v for _ in range(200)]
    assert max(abs(v) for v in speeds) <= 1.0 + 3.0
    assert speeds[-1] == pytest.approx(1.0 + 3.0 * 1000.0 / 1005.0, rel=1e-9)
    assert make_tracker("backstepping", tau_s=0.0).step(robot, desired, DT).v > 1e4


@pytest.mark.parametrize("kind", TRACKER_KINDS)
def test_extreme_but_finite_inputs_give_a_finite_command_or_a_clear_error(kind: str) -> None:
    tracker = make_tracker(kind)
    with pytest.raises(ValueError, match="overflows"):
        tracker.step(Pose(-1.7e308, 0.0, 0.0), DesiredState(1.7e308, 0.0, 0.0, 1.0, 0.0), DT)
    with pytest.raises(ValueError, match="overflows"):
        tracker.step(Pose(0.0, 0.0, -1.7e308), DesiredState(0.0, 0.0, 1.7e308, 1.0, 0.0), DT)
    far_left = (Pose(0.0, -1e300, 0.0), DesiredState(0.0, 1e300, 0.0, 1e10, 0.0), 1.0)
    if kind in ("neural", "backstepping"):
        with pytest.raises(ValueError, match="overflows"):  # w = k2 vd eL overflows
            make_tracker(kind, tau_s=0.0).step(*far_left)
    elif kind == "neural_bounded":  # its turn neuron saturates instead: w stays <= b_w
        bounded = make_tracker(kind, tau_s=0.0)
        bounded.step(*far_left)
        assert bounded.step(*far_left).w == pytest.approx(NeuralBoundedParams().b_w)
    cmd = tracker.step(Pose(-1e300, 0.0, 0.0), DesiredState(1e300, 0.0, 0.0, 1.0, 0.0), DT)
    assert math.isfinite(cmd.v)
    assert math.isfinite(cmd.w)


@pytest.mark.parametrize("kind", TRACKER_KINDS)
@pytest.mark.parametrize("laps", [1, -1, 7, -1000])
def test_poses_that_differ_by_two_pi_in_heading_give_identical_commands(
    kind: str, laps: int
) -> None:
    shift = 2.0 * math.pi * laps
    t1, t2 = make_tracker(kind), make_tracker(kind)
    for k in range(30):
        robot = Pose(0.2 * k, 0.1, 0.4 + 0.05 * k)
        desired = DesiredState(0.25 * k, 0.3, 3.1, 1.0, 0.5)
        c1 = t1.step(robot, desired, DT)
        c2 = t2.step(Pose(robot.x, robot.y, robot.theta + shift),
                     DesiredState(desired.x, desired.y, desired.theta - shift, 1.0, 0.5), DT)
        # Identical up to the rounding of theta + 2 pi k itself (one ulp of the shifted
        # heading, times the gains and distances here, < 1000).
        tol = 1e3 * math.ulp(abs(shift) + 4.0)
        assert (c2.v, c2.w) == pytest.approx((c1.v, c1.w), abs=tol)


def test_heading_error_is_continuous_across_plus_minus_pi() -> None:
    # robot heading 3.1, desired -3.1: the error is +0.083 rad, not -6.2.
    tracker = make_tracker("neural", tau_s=0.0)
    cmd = tracker.step(Pose(0.0, 0.0, 3.1), DesiredState(0.0, 0.0, -3.1, 1.0, 0.0), DT)
    e_th = 2.0 * math.pi - 6.2
    assert cmd.w == pytest.approx(2.0 * math.sin(e_th), abs=1e-12)


def test_neural_speed_does_not_jump_when_the_error_jumps_but_backstepping_does() -> None:
    robot = Pose(0.0, 0.0, 0.0)
    neural = make_tracker("neural", tau_s=0.0)
    back = make_tracker("backstepping", tau_s=0.0)
    before = DesiredState(0.0, 0.0, 0.0, 1.0, 0.0)
    after = DesiredState(2.0, 0.0, 0.0, 1.0, 0.0)  # the desired point jumps 2 m ahead
    n0, b0 = neural.step(robot, before, DT).v, back.step(robot, before, DT).v
    n1, b1 = neural.step(robot, after, DT).v, back.step(robot, after, DT).v
    assert abs(n1 - n0) == 0.0  # vs reacts over the next period, not at once
    n2 = neural.step(robot, after, DT).v
    assert abs(n2 - n1) < 0.1
    assert b1 - b0 == pytest.approx(20.0)


def test_reset_restarts_the_neural_tracker_from_rest() -> None:
    tracker = NeuralTracker(NeuralParams(**LINE_GAINS))
    robot, desired = Pose(0.0, 3.2, 0.0), DesiredState(0.0, 5.0, 0.0, 1.0, 0.0)
    first = tracker.step(robot, desired, DT)
    for _ in range(50):
        tracker.step(robot, DesiredState(2.0, 5.0, 0.0, 1.0, 0.0), DT)
    assert tracker.state.vs != 0.0
    tracker.reset()
    assert tracker.state == NeuralState(0.0, 0.0)
    assert tracker.step(robot, desired, DT) == first


@pytest.mark.parametrize("kind", TRACKER_KINDS)
@pytest.mark.parametrize(
    ("robot", "desired", "dt", "match"),
    [(Pose(math.nan, 0, 0), DesiredState(0, 0, 0, 1, 0), DT, "robot.x must be finite"),
     (Pose(0, 0, math.inf), DesiredState(0, 0, 0, 1, 0), DT, "robot.theta must be finite"),
     (Pose(0, 0, 0), DesiredState(0, 0, 0, math.nan, 0), DT, "desired v must be finite"),
     (Pose(0, 0, 0), DesiredState(0, 0, 0, 1, -math.inf), DT, "desired w must be finite"),
     (Pose(0, 0, 0), DesiredState(0, 0, 0, 1, 0), 0.0, "dt must be > 0"),
     (Pose(0, 0, 0), DesiredState(0, 0, 0, 1, 0), math.nan, "dt must be finite"),
     (Pose(0, 0, 0), DesiredState(0, 0, 0, -1, 0), DT, "desired v must be >= 0")],
)
def test_bad_inputs_raise_a_clear_error_and_leave_the_state_unchanged(
    kind: str, robot: Pose, desired: DesiredState, dt: float, match: str
) -> None:
    tracker = make_tracker(kind)
    good_robot, good_desired = Pose(0.0, 0.0, 0.0), DesiredState(1.0, 0.5, 0.0, 1.0, 0.0)
    reference = make_tracker(kind)
    for t in (tracker, reference):
        t.step(good_robot, good_desired, DT)
    with pytest.raises(ValueError, match=match):
        tracker.step(robot, desired, dt)
    after = tracker.step(good_robot, good_desired, DT)
    assert after == reference.step(good_robot, good_desired, DT)


def test_pure_pursuit_follows_a_circle_exactly_when_on_it() -> None:
    ref = CircleReference((0.0, 0.0), 2.0, 1.0)
    d = ref.sample(1.3)
    cmd = make_tracker("pure_pursuit", lookahead_m=0.8, tau_s=0.0).step(d.pose, d, DT)
    assert cmd.v == pytest.approx(1.0)
    assert cmd.w == pytest.approx(0.5, abs=1e-12)


def test_pure_pursuit_steers_toward_the_path_and_keeps_the_desired_speed() -> None:
    # robot 1 m right of the line y = 0 and 3 m behind the desired point: turn left, v = vd.
    cmd = make_tracker("pure_pursuit", lookahead_m=1.0, tau_s=0.0).step(
        Pose(-3.0, -1.0, 0.0), DesiredState(0.0, 0.0, 0.0, 1.0, 0.0), DT)
    assert cmd.v == 1.0
    assert cmd.w > 0.0


def test_pure_pursuit_turns_fully_when_the_goal_is_behind() -> None:
    cmd = make_tracker("pure_pursuit", lookahead_m=1.0, tau_s=0.0).step(
        Pose(10.0, 0.0, 0.0), DesiredState(0.0, 0.0, 0.0, 1.0, 0.0), DT)
    assert cmd.w == pytest.approx(2.0 / 9.0)  # 2 v / d with the goal 9 m straight behind


def test_make_tracker_lists_the_valid_kinds_for_an_unknown_one() -> None:
    with pytest.raises(ValueError, match="neural, neural_bounded, backstepping, pure_pursuit"):
        make_tracker("pid")


def test_make_tracker_names_an_unknown_gain_and_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match=r"k9.*valid gains: a, b, d, k2, k3, tau_s"):
        make_tracker("neural", k9=1.0)


@pytest.mark.parametrize(
    ("kind", "gains", "match"),
    [("neural", {"k2": 0.0}, "k2 must be > 0"),
     ("neural", {"a": -1.0}, "a must be >= 0"),
     ("neural", {"b": 3.0, "d": 2.0}, "b and d must be equal"),
     ("neural", {"tau_s": math.inf}, "tau_s must be finite"),
     ("backstepping", {"c1": -2.0}, "c1 must be > 0"),
     ("pure_pursuit", {"lookahead_m": 0.0}, "lookahead_m must be > 0")],
)
def test_make_tracker_names_a_gain_out_of_range(
    kind: str, gains: dict[str, float], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        make_tracker(kind, **gains)


def test_every_kind_has_its_name_and_gains() -> None:
    for kind in TRACKER_KINDS:
        assert make_tracker(kind).name == kind
    assert tracker_gains("backstepping") == ("c1", "c2", "c3", "tau_s")
    assert tracker_gains("pure_pursuit") == ("lookahead_m", "tau_s")
    assert PurePursuitParams().lookahead_m > 0.0


@given(
    robot=st.tuples(finite_pos, finite_pos, any_heading),
    desired=st.tuples(finite_pos, finite_pos, any_heading, st.floats(0.0, 50.0),
                      st.floats(-50, 50)),
    steps=st.integers(1, 5), dt=st.floats(1e-3, 1.0),
)
@settings(max_examples=200, deadline=None)
def test_the_tracker_runs_the_one_neural_law_on_the_eq_3_error(
    robot: tuple[float, float, float], desired: tuple[float, float, float, float, float],
    steps: int, dt: float,
) -> None:
    p = NeuralParams()
    tracker = NeuralTracker(p)
    vs = t_s = 0.0
    for _ in range(steps):
        cmd = tracker.step(Pose(*robot), DesiredState(*desired), dt)
        err = tracking_error(Pose(*robot), DesiredState(*desired))
        v, w, vs = neural_law(p, vs, t_s, err.e_d, err.e_l, err.e_theta, *desired[3:], dt)
        t_s += dt
        assert (v, w) == (cmd.v, cmd.w)
        assert vs == tracker.state.vs


def test_the_tracker_names_a_non_finite_pose_and_keeps_its_state() -> None:
    tracker = NeuralTracker()
    tracker.step(Pose(0.0, 0.0, 0.0), DesiredState(1.0, 0.0, 0.0, 1.0, 0.0), DT)
    before = tracker.state
    with pytest.raises(ValueError, match=r"robot\.y must be finite"):
        tracker.step(Pose(0.0, math.nan, 0.0), DesiredState(1.0, 0.0, 0.0, 1.0, 0.0), DT)
    assert tracker.state == before


def test_poses_too_far_apart_raise_instead_of_corrupting_the_neuron() -> None:
    # |dx| = |dy| = 1.7e308 is finite, but e_d = cos(pi/4) dx + sin(pi/4) dy overflows
    # while e_l = 0: the command alone would look finite.
    tracker = NeuralTracker()
    with pytest.raises(ValueError, match="too far apart"):
        tracker.step(Pose(-0.85e308, -0.85e308, math.pi / 4),
                     DesiredState(0.85e308, 0.85e308, 0.0, 1.0, 0.0), DT)
    assert tracker.state == NeuralState()


def test_gains_given_as_ints_or_numpy_scalars_are_stored_as_floats() -> None:
    import numpy as np

    p = NeuralParams(a=5, b=np.float32(3.0), d=3, k2=np.int64(5), k3=2.0, tau_s=0)  # type: ignore[arg-type]
    assert all(type(getattr(p, name)) is float for name in tracker_gains("neural"))
    with pytest.raises(ValueError, match="gain k3 must be a number"):
        NeuralParams(k3="2")  # type: ignore[arg-type]


@given(
    kind=st.sampled_from(TRACKER_KINDS),
    robot=st.tuples(finite_pos, finite_pos, any_heading),
    desired=st.tuples(finite_pos, finite_pos, any_heading, st.floats(0.0, 50.0),
                      st.floats(-50, 50)),
    dt=st.floats(1e-3, 1.0), steps=st.integers(1, 10),
)
@settings(max_examples=300, deadline=None)
def test_every_tracker_returns_finite_commands_for_any_finite_input(
    kind: str, robot: tuple[float, float, float],
    desired: tuple[float, float, float, float, float], dt: float, steps: int,
) -> None:
    tracker = make_tracker(kind)
    for _ in range(steps):
        cmd = tracker.step(Pose(*robot), DesiredState(*desired), dt)
        assert math.isfinite(cmd.v)
        assert math.isfinite(cmd.w)


@pytest.mark.parametrize("vd", [5e-324, 1e-300, 1e-9])
def test_pure_pursuit_survives_a_vanishing_desired_speed_with_a_yaw_rate(vd: float) -> None:
    # wd / vd is a huge curvature (found by hypothesis: 1.0 / 5e-324 is inf).
    cmd = make_tracker("pure_pursuit", tau_s=0.0).step(
        Pose(0.0, 0.0, 0.0), DesiredState(0.0, 0.0, 0.0, vd, 1.0), DT)
    assert math.isfinite(cmd.w)
    assert cmd.v == vd


def test_inputs_whose_sum_overflows_but_which_are_all_finite_are_still_tracked() -> None:
    # The fast finiteness test sums the inputs; 1.5e308 + 1.5e308 is inf, yet every input
    # is finite and the error is zero, so the step must go on and match the pure step.
    big = 1.5e308
    cmd = make_tracker("neural", tau_s=0.0).step(
        Pose(big, big, 0.0), DesiredState(big, big, 0.0, 1.0, 0.0), DT)
    assert (cmd.v, cmd.w) == (1.0, 0.0)
