"""The shunting neuron of eq 9 and its exact zero-order-hold discretisation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.neuron import (
    NeuronParams,
    forward_euler_step,
    neuron_step,
    shunting_equilibrium,
    shunting_zoh,
)

A, B, D = 5.0, 3.0, 3.0


def _rk4_eq9(vs: float, e: float, a: float, b: float, d: float, dt: float, n: int) -> float:
    """Eq 9 integrated by classical RK4 with n sub-steps: an independent reference."""
    f, g = max(e, 0.0), max(-e, 0.0)

    def rhs(v: float) -> float:
        return -a * v + (b - v) * f - (d + v) * g

    h = dt / n
    for _ in range(n):
        k1 = rhs(vs)
        k2 = rhs(vs + 0.5 * h * k1)
        k3 = rhs(vs + 0.5 * h * k2)
        k4 = rhs(vs + h * k3)
        vs += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return vs


@pytest.mark.parametrize("e_d", [0.1, 1.8, 10.0, 1000.0])
def test_vs_converges_to_b_ed_over_a_plus_ed_under_constant_positive_error(e_d: float) -> None:
    vs = 0.0
    for _ in range(2000):  # 20 s at dt = 0.01, >> 1/(A + e) = 0.2 s
        vs = shunting_zoh(vs, e_d, A, B, D, 0.01)
    assert vs == pytest.approx(B * e_d / (A + e_d), rel=1e-12)


def test_vs_converges_to_minus_d_abs_ed_over_a_plus_abs_ed_under_negative_error() -> None:
    vs = 2.5
    for _ in range(2000):
        vs = shunting_zoh(vs, -2.0, A, 1.0, 2.0, 0.01)
    assert vs == pytest.approx(-2.0 * 2.0 / (A + 2.0), rel=1e-12)


@pytest.mark.parametrize(("vs", "e_d", "dt"), [(0.0, 1.8, 0.01), (2.9, -0.5, 0.3),
                                                (-1.0, 4.0, 1.0), (1.0, 0.0, 0.05)])
def test_zoh_step_equals_a_fine_rk4_solution_of_eq9(vs: float, e_d: float, dt: float) -> None:
    assert shunting_zoh(vs, e_d, A, B, D, dt) == pytest.approx(
        _rk4_eq9(vs, e_d, A, B, D, dt, 4000), abs=1e-12
    )


@given(
    vs=st.floats(-3.0, 3.0), e_d=st.floats(-50.0, 50.0), dt=st.floats(1e-3, 1.0),
)
@settings(max_examples=200, deadline=None)
def test_two_half_steps_equal_one_full_step_because_the_step_is_exact(
    vs: float, e_d: float, dt: float
) -> None:
    once = shunting_zoh(vs, e_d, A, B, D, dt)
    twice = shunting_zoh(shunting_zoh(vs, e_d, A, B, D, dt / 2), e_d, A, B, D, dt / 2)
    assert twice == pytest.approx(once, abs=1e-12)


@given(
    vs0=st.floats(0.0, 1.0),
    errors=st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=50),
    dts=st.lists(st.floats(1e-3, 1.0), min_size=1, max_size=50),
    a=st.floats(0.0, 100.0), b=st.floats(0.01, 100.0), d=st.floats(0.01, 100.0),
)
@settings(max_examples=300, deadline=None)
def test_vs_stays_in_minus_d_b_for_any_error_and_control_period(
    vs0: float, errors: list[float], dts: list[float], a: float, b: float, d: float
) -> None:
    vs = min(b, -d + vs0 * (b + d))  # anywhere in [-D, B]; -d + (b + d) can round above b
    for k, e in enumerate(errors):
        vs = shunting_zoh(vs, e, a, b, d, dts[k % len(dts)])
        assert -d <= vs <= b
        assert math.isfinite(vs)


def test_a_one_kilometre_error_drives_vs_to_its_equilibrium_below_b_in_one_step() -> None:
    vs = shunting_zoh(0.0, 1000.0, A, B, D, 0.01)
    v_eq = B * 1000.0 / 1005.0
    assert vs == pytest.approx(v_eq * (1.0 - math.exp(-10.05)), rel=1e-14)
    assert 0.0 < vs < B


def test_forward_euler_diverges_where_the_exact_step_stays_bounded() -> None:
    # (A + |e|) dt = (5 + 1000) * 0.01 = 10.05 > 2: Euler's amplification |1 - 10.05| > 1.
    euler = exact = 0.0
    for k in range(20):
        e = 1000.0 if k % 2 == 0 else -1000.0
        euler = forward_euler_step(euler, e, A, B, D, 0.01)
        exact = shunting_zoh(exact, e, A, B, D, 0.01)
    assert abs(euler) > 1e10
    assert -D <= exact <= B


def test_zero_decay_and_zero_error_hold_the_state() -> None:
    assert shunting_zoh(1.25, 0.0, 0.0, B, D, 0.5) == 1.25


def test_zero_error_decays_toward_rest_at_rate_a() -> None:
    assert shunting_zoh(2.0, 0.0, A, B, D, 0.1) == pytest.approx(2.0 * math.exp(-0.5), rel=1e-14)


def test_equilibrium_is_inside_the_bounds_for_huge_errors() -> None:
    assert shunting_equilibrium(A, B, D, 1e308) == pytest.approx(B)
    assert shunting_equilibrium(A, B, D, -1e308) == pytest.approx(-D)
    assert shunting_equilibrium(A, B, D, 1e308) <= B
    assert shunting_equilibrium(A, B, D, -1e308) >= -D


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"a": -1.0, "b": 3.0, "d": 3.0}, "a must be >= 0"),
     ({"a": 5.0, "b": 0.0, "d": 3.0}, "b must be > 0"),
     ({"a": 5.0, "b": 3.0, "d": math.nan}, "d must be finite"),
     ({"a": 5.0, "b": 3.0, "d": True}, "d must be a number")],
)
def test_neuron_params_reject_bad_values_naming_the_parameter(
    kwargs: dict[str, float], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        NeuronParams(**kwargs)


def test_neuron_step_validates_its_inputs() -> None:
    p = NeuronParams(A, B, D)
    assert neuron_step(p, 0.0, 1.0, 0.01) == shunting_zoh(0.0, 1.0, A, B, D, 0.01)
    with pytest.raises(ValueError, match="finite"):
        neuron_step(p, 0.0, math.inf, 0.01)
    with pytest.raises(ValueError, match="dt must be >= 0"):
        neuron_step(p, 0.0, 1.0, -0.01)
    with pytest.raises(ValueError, match="outside"):
        neuron_step(p, 3.5, 1.0, 0.01)
