"""The simulated rover: physics against the closed form, sensor model, stamping, gating."""

from __future__ import annotations

import math
import statistics

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.sim.plant import Plant, PlantConfig, SensorModel, Steering

from neurotrack.geometry import Command, Pose
from neurotrack.rover import RoverLimits, RoverParams

IDEAL = RoverParams(lag_k=None, limits=RoverLimits())


def _plant(**config: object) -> Plant:
    config.setdefault("rover", IDEAL)
    plant = Plant(PlantConfig(**config))  # type: ignore[arg-type]
    plant.set_armed(True)
    return plant


@pytest.mark.parametrize("physics_hz", [50.0, 200.0, 1000.0])
def test_zero_noise_straight_motion_matches_the_closed_form_unicycle(physics_hz: float) -> None:
    #   start (1, 2) heading 0.3 rad, v = 1.5 m/s, w = 0, for 4 s
    #   x(t) = 1 + 1.5 t cos 0.3,  y(t) = 2 + 1.5 t sin 0.3
    plant = _plant(physics_hz=physics_hz, start=Pose(1.0, 2.0, 0.3))
    plant.command(Command(1.5, 0.0), 0.0)
    plant.advance_to(4.0)
    s = plant.state
    assert plant.t_s == pytest.approx(4.0)
    assert s.x == pytest.approx(1.0 + 6.0 * math.cos(0.3), abs=1e-6)
    assert s.y == pytest.approx(2.0 + 6.0 * math.sin(0.3), abs=1e-6)
    assert s.theta == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize("physics_hz", [50.0, 200.0, 1000.0])
def test_zero_noise_constant_turn_matches_the_closed_form_arc(physics_hz: float) -> None:
    #   v = 1, w = 0.5: a circle of radius 2 about (x0 - 2 sin th0, y0 + 2 cos th0)
    th0, v, w, t = -0.4, 1.0, 0.5, 9.0
    plant = _plant(physics_hz=physics_hz, start=Pose(0.5, -1.0, th0))
    plant.command(Command(v, w), 0.0)
    plant.advance_to(t)
    s = plant.state
    r = v / w
    assert s.x == pytest.approx(0.5 + r * (math.sin(th0 + w * t) - math.sin(th0)), abs=1e-6)
    assert s.y == pytest.approx(-1.0 - r * (math.cos(th0 + w * t) - math.cos(th0)), abs=1e-6)
    assert s.theta == pytest.approx(math.remainder(th0 + w * t, 2 * math.pi), abs=1e-9)


def test_batched_advance_gives_the_same_trajectory_as_single_steps() -> None:
    a = _plant(rover=RoverParams(lag_k=8.0, limits=RoverLimits(2.0, 1.5, 1.0, 3.0)))
    b = _plant(rover=RoverParams(lag_k=8.0, limits=RoverLimits(2.0, 1.5, 1.0, 3.0)))
    for plant in (a, b):
        plant.command(Command(1.8, 0.7), 0.1)
        plant.command(Command(-0.5, -0.9), 2.3)
    for k in range(1, 1001):
        a.advance_to(k * 0.005)
    b.advance_to(5.0)
    assert a.state == b.state
    assert a.step_count == b.step_count == 1000


def test_a_command_takes_effect_at_the_first_step_at_or_after_its_stamp() -> None:
    plant = _plant(physics_hz=100.0)
    plant.command(Command(1.0, 0.0), 0.5)
    plant.advance_to(0.5)
    assert plant.state.x == 0.0
    plant.advance_to(0.51)
    assert plant.state.x == pytest.approx(0.01)


def test_a_held_command_stops_by_itself_when_not_renewed() -> None:
    plant = _plant(physics_hz=100.0)
    plant.command(Command(1.0, 0.0), 0.0, hold_s=1.0)
    plant.advance_to(3.0)
    assert plant.state.x == pytest.approx(1.0, abs=0.011)
    assert plant.state.v == 0.0


def test_a_disarmed_rover_does_not_move() -> None:
    plant = Plant(PlantConfig(rover=IDEAL))
    plant.command(Command(1.0, 0.5), 0.0)
    plant.advance_to(2.0)
    assert (plant.state.x, plant.state.y, plant.state.theta) == (0.0, 0.0, 0.0)


def test_a_mode_change_stops_the_rover_and_drops_pending_commands() -> None:
    plant = _plant(physics_hz=100.0)
    plant.command(Command(1.0, 0.0), 0.0)
    plant.command(Command(2.0, 0.0), 2.0)
    plant.advance_to(1.0)
    plant.set_mode("HOLD")
    plant.advance_to(3.0)
    assert plant.state.x == pytest.approx(1.0)
    assert plant.state.v == 0.0


def test_wheel_slip_scales_the_distance_travelled() -> None:
    plant = _plant(slip_factor=0.6)
    plant.command(Command(1.0, 0.0), 0.0)
    plant.advance_to(5.0)
    assert plant.state.x == pytest.approx(3.0, abs=1e-6)


def test_noise_is_reproducible_with_a_seed_and_differs_with_another() -> None:
    sensor = SensorModel(position_sigma_m=0.1, heading_sigma_rad=0.05)

    def poses(seed: int) -> list[Pose]:
        plant = _plant(sensor=sensor, seed=seed)
        out = []
        for k in range(1, 50):
            m = plant.measure(k * 0.1)
            assert m is not None
            out.append(m.pose)
        return out

    assert poses(7) == poses(7)
    assert poses(7) != poses(8)


def test_noise_has_the_configured_sigma_and_the_bias_offsets_heading() -> None:
    sensor = SensorModel(position_sigma_m=0.2, heading_sigma_rad=0.05, heading_bias_rad=0.1)
    plant = _plant(sensor=sensor, seed=3, physics_hz=100.0)
    xs, ths = [], []
    for k in range(1, 4001):
        m = plant.measure(k * 0.01)
        assert m is not None
        xs.append(m.pose.x)
        ths.append(m.pose.theta)
    assert statistics.pstdev(xs) == pytest.approx(0.2, rel=0.06)
    assert statistics.pstdev(ths) == pytest.approx(0.05, rel=0.06)
    assert statistics.fmean(ths) == pytest.approx(0.1, abs=0.005)
    assert statistics.fmean(xs) == pytest.approx(0.0, abs=0.02)


def test_latency_reports_the_true_pose_of_latency_seconds_ago() -> None:
    plant = _plant(sensor=SensorModel(latency_s=0.25), physics_hz=100.0)
    plant.command(Command(1.0, 0.0), 0.0)
    m = plant.measure(2.0)
    assert m is not None
    assert m.sample_t_s == pytest.approx(1.75)
    assert m.pose.x == pytest.approx(1.75, abs=1e-9)
    assert plant.state.x == pytest.approx(2.0, abs=1e-9)


def test_loss_probability_drops_that_fraction_of_messages() -> None:
    plant = _plant(sensor=SensorModel(loss_probability=0.3), seed=11)
    lost = sum(plant.drop_message(0.0) for _ in range(10_000))
    assert 2800 <= lost <= 3200
    lossless = _plant()
    assert not any(lossless.drop_message(0.0) for _ in range(1000))


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("physics_hz", 0.0, "physics_hz"),
        ("slip_factor", 1.5, "slip_factor"),
        ("start", Pose(math.nan, 0.0, 0.0), "start"),
    ],
)
def test_a_bad_plant_config_names_the_field(field: str, value: object, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        PlantConfig(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value"),
    [("position_sigma_m", -0.1), ("latency_s", 11.0), ("loss_probability", 1.2),
     ("heading_bias_rad", math.inf)],
)
def test_a_bad_sensor_model_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        SensorModel(**{field: value})  # type: ignore[arg-type]


def test_a_non_finite_command_is_refused_and_the_previous_one_stays() -> None:
    plant = _plant()
    plant.command(Command(1.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        plant.command(Command(math.nan, 0.0), 0.5)
    plant.advance_to(1.0)
    assert plant.state.x == pytest.approx(1.0)


def test_an_unknown_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="valid modes"):
        _plant().set_mode("TURBO")


def test_the_physics_never_steps_past_the_end_of_a_run() -> None:
    plant = _plant(physics_hz=100.0)
    plant.end_s = 1.0
    plant.advance_to(5.0)
    assert plant.measure(3.0) is not None
    assert plant.step_count == 100


def test_link_loss_draws_are_reproducible_with_a_seed() -> None:
    def draws(seed: int) -> list[bool]:
        plant = _plant(sensor=SensorModel(loss_probability=0.5), seed=seed)
        return [plant.drop_message(0.0) for _ in range(200)]

    assert draws(5) == draws(5)
    assert draws(5) != draws(6)


@settings(max_examples=40, deadline=None)
@given(
    commands=st.lists(
        st.tuples(st.floats(0.0, 3.0), st.floats(-2.5, 2.5), st.floats(-3.0, 3.0)),
        max_size=8,
    ),
    wakes=st.lists(st.floats(0.0, 3.0), max_size=30),
)
def test_any_batching_of_physics_steps_gives_the_same_trajectory(
    commands: list[tuple[float, float, float]], wakes: list[float]
) -> None:
    rover = RoverParams(lag_k=6.0, limits=RoverLimits(2.0, 1.5, 1.5, 4.0))
    a, b = _plant(rover=rover), _plant(rover=rover)
    for plant in (a, b):
        for t, v, w in commands:
            plant.command(Command(v, w), t)
    for t in sorted(wakes):
        a.advance_to(t)
    a.advance_to(3.0)
    b.advance_to(3.0)
    assert a.state == b.state


# -- steering: a car's rules (ArduPilot's SITL car, docs/ARDUPILOT.md parity table) -----------

LAGGED = RoverParams(lag_k=10.0, limits=RoverLimits(2.0, 2.0, 2.0, 6.0))


def _car_and_skid(cmd: Command, until_s: float) -> tuple[Plant, Plant]:
    """A car and a skid plant, each given ``cmd`` from rest until ``until_s``."""
    car = _plant(rover=LAGGED, steering=Steering("car"))
    skid = _plant(rover=LAGGED, steering=Steering("skid"))
    for plant in (car, skid):
        plant.command(cmd, 0.0)
        plant.advance_to(until_s)
    return car, skid


def test_a_car_cannot_turn_in_place_and_a_skid_can() -> None:
    car, skid = _car_and_skid(Command(0.0, 0.5), 4.0)
    assert car.state.theta == 0.0
    assert skid.state.theta == pytest.approx(2.0, abs=0.06)  # 0.5 rad/s, less the lag


@pytest.mark.parametrize("radius_m", [0.5, 0.9, 2.0])
def test_a_car_turns_no_tighter_than_its_turning_radius(radius_m: float) -> None:
    plant = _plant(rover=LAGGED, steering=Steering("car", min_turn_radius_m=radius_m))
    plant.command(Command(0.8, 2.0), 0.0)  # asks for a 0.4 m circle
    plant.advance_to(3.0)
    s = plant.state
    assert s.v == pytest.approx(0.8, abs=1e-6)
    assert abs(s.w) == pytest.approx(min(0.8 / radius_m, 2.0), rel=0.02)


def test_a_car_under_the_stop_speed_with_a_zero_target_coasts_on() -> None:
    # ArduPilot cuts the throttle (ATC_STOP_SPEED 0.1 m/s); the SITL car rolled from
    # 0.074 m/s to standstill in ~2.7 s. The plant: the speed decays with tau = 1 s.
    car, skid = _car_and_skid(Command(0.08, 0.0), 3.0)
    for plant in (car, skid):
        plant.command(Command(0.0, 0.0), 3.0)
    x0 = car.state.x
    car.advance_to(4.0)
    skid.advance_to(4.0)
    assert car.state.v == pytest.approx(0.08 * math.exp(-1.0), rel=0.03)
    assert skid.state.v == pytest.approx(0.0, abs=1e-4)  # the lag, k = 10 1/s
    car.advance_to(12.0)
    assert car.state.x - x0 == pytest.approx(0.08 * 1.0, rel=0.05)  # v0 tau in all


def test_a_car_above_the_stop_speed_brakes_then_coasts_from_the_stop_speed() -> None:
    car = _plant(rover=LAGGED, steering=Steering("car"))
    car.command(Command(0.8, 0.0), 0.0)
    car.advance_to(3.0)
    car.command(Command(0.0, 0.0), 3.0)
    car.advance_to(3.5)  # the lag brakes: 0.8 e^-5 would be 0.005 m/s
    assert 0.05 < car.state.v <= 0.1


@pytest.mark.parametrize(("field_name", "value", "named"), [
    ("kind", "tank", "steering kind"), ("min_turn_radius_m", 0.0, "min_turn_radius_m"),
    ("stop_speed_mps", -0.1, "stop_speed_mps"), ("coast_tau_s", math.nan, "coast_tau_s")])
def test_a_bad_steering_setting_is_refused_naming_it(field_name: str, value: object,
                                                     named: str) -> None:
    with pytest.raises(ValueError, match=named):
        Steering(**{field_name: value})  # type: ignore[arg-type]
