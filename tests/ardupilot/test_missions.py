"""Issue 8's acceptance on the real autopilot: missions flown with the stock config.

The daemon runs with the stock ``deploy/neurotrack.yaml`` (only the link URLs changed;
``--state-dir`` for its state), the mission goes up with ``neurotrack upload`` and the
operator engages from a ground station (GUIDED, then arm). Verdicts come from
ArduPilot's own reports on the observer's link: SIMSTATE (the simulator's true
position) and, for the lat/lon mission, GLOBAL_POSITION_INT (where ArduPilot
itself says the rover is).

Acceptance (issue 8): every waypoint passed within 0.3 m, the stop within 0.3 m of
the last one, cross-track RMS at most half of ArduPilot's own AUTO on the same
mission, on both models.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from neurotrack.service.config import load_config

from .conftest import SPEEDUP
from .flights import (
    Flight,
    achieved_speedup,
    daemon_timing,
    fly_auto,
    fly_daemon_undisturbed,
)
from .judge import RunMetrics, max_abs_rate_of_change, waypoints_passed_in_order
from .missions import LONG_LEG, OCTAGON, SQUARE, SQUARE_EAST, SQUARE_SOUTH, Mission
from .procs import MODELS, STOCK_CONFIG, ArduPilotDist

pytestmark = pytest.mark.timeout(900)

STOCK_CRUISE_MPS = 0.8
PASS_M = 0.3
FIRST_MOTION_S = 1.0  # issue 13 item 2
START_WINDOW_S = 5.0  # [sim s] from engage: cruise is reached in about 2 s
CORNER_MISS_M = 0.10  # issue 13 item 3: AUTO's miss on the square or better


def _explain(flight: Flight) -> str:
    """What a failed claim needs to be read: the metrics, how well the machine kept the
    speed-up (a stall of 60 ms real is 0.3 s simulated at 5x), and the journal's end."""
    metrics = flight.metrics()
    timing = (None if flight.daemon_state_dir is None
              else daemon_timing(flight.daemon_state_dir, flight.daemon_log))
    return (f"{flight.label} on {flight.model}: finished={flight.finished} {metrics}\n"
            f"ArduPilot speed-up achieved {achieved_speedup(flight.observer):.2f}x of"
            f" {SPEEDUP:g}x; daemon {timing}\n"
            f"daemon journal (tail):\n{flight.daemon_log[-2500:]}")


def _fly_stock(ardupilot: ArduPilotDist, workdir: Path, model: str, mission: Mission) -> Flight:
    """``mission`` with the stock config at the stock cruise, flown again once if the
    machine disturbed the first flight (flights.fly_daemon_undisturbed)."""
    return fly_daemon_undisturbed(ardupilot, workdir, model=model, speedup=SPEEDUP,
                                  mission=mission, cruise_mps=STOCK_CRUISE_MPS)

def _passed_and_stopped(flight: Flight) -> RunMetrics:
    """The flight finished, passed every waypoint and stopped within PASS_M; its metrics."""
    metrics = flight.metrics()
    assert metrics is not None, _explain(flight)
    assert flight.finished, _explain(flight)
    assert metrics.worst_waypoint_miss_m <= PASS_M, _explain(flight)
    assert metrics.stop_distance_m <= PASS_M, _explain(flight)
    return metrics


def _assert_half_of_auto_s_cross_track(ardupilot: ArduPilotDist, tmp_path: Path, ours: Flight,
                                       mission: Mission) -> None:
    """AUTO flies ``mission`` on ``ours``'s model; our cross-track must be at most half."""
    theirs = fly_auto(ardupilot, tmp_path / "auto", model=ours.model, speedup=SPEEDUP,
                      mission=mission, cruise_mps=STOCK_CRUISE_MPS)
    ours_m, theirs_m = ours.metrics(), theirs.metrics()
    assert theirs.finished, "ArduPilot's AUTO did not finish"
    assert theirs_m is not None
    assert ours.finished, _explain(ours)
    assert ours_m is not None
    assert ours_m.cross_track_rms_m <= 0.5 * theirs_m.cross_track_rms_m, (
        f"neurotrack {ours_m.cross_track_rms_m:.3f} m vs AUTO "
        f"{theirs_m.cross_track_rms_m:.3f} m\n{_explain(ours)}")



@pytest.fixture(scope="module", params=MODELS)
def stock_square(request: pytest.FixtureRequest, ardupilot: ArduPilotDist,
                 tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """The 20 m square with the stock config, flown once per model for the tests below."""
    model = str(request.param)
    return _fly_stock(ardupilot, tmp_path_factory.mktemp(f"square-{model}"), model, SQUARE)


def test_stock_config_passes_every_waypoint_of_the_square_and_stops_on_the_last(
        stock_square: Flight) -> None:
    flight = stock_square
    metrics = _passed_and_stopped(flight)
    assert metrics.waypoints_passed == len(SQUARE.waypoints_enu), _explain(flight)


def test_stock_config_passes_each_corner_of_the_square_within_0_1_m_counter_steering_at_most_once(
        stock_square: Flight) -> None:
    """Issue 13 item 3: the corners pass their waypoints within AUTO's miss (0.08 m on the
    car, 0.13 m on the skid, docs/ARDUPILOT.md), and the true yaw rate reverses (beyond
    0.1 rad/s) at most once per corner (the square has three; the fourth point is the stop)."""
    flight = stock_square
    metrics = flight.metrics()
    assert metrics is not None, _explain(flight)
    assert flight.finished, _explain(flight)
    assert metrics.worst_waypoint_miss_m <= CORNER_MISS_M, _explain(flight)
    assert metrics.yaw_rate_sign_changes <= len(SQUARE.waypoints_enu) - 1, _explain(flight)


def test_stock_config_first_motion_is_within_1_s_of_arming_with_no_step_in_speed(
        stock_square: Flight) -> None:
    """Issue 13 item 2: from the first 10 Hz heartbeat armed in GUIDED to 5 cm of true
    motion within 1.0 s (AUTO: 1.1-1.2 s), and over the start (its first
    ``START_WINDOW_S``) the true speed's change over any 0.25 s within the stock
    limits.max_accel_mps2 (a step to cruise would be ~3 m/s^2)."""
    flight = stock_square
    metrics = flight.metrics()
    assert metrics is not None, _explain(flight)
    assert flight.engage_s is not None, _explain(flight)
    assert metrics.engage_to_motion_s is not None, _explain(flight)
    assert metrics.engage_to_motion_s <= FIRST_MOTION_S, _explain(flight)
    engage = flight.engage_s
    start = [v for v in flight.observer.speeds(flight.boot)
             if engage <= v.t_s <= engage + START_WINDOW_S]
    stock = load_config(STOCK_CONFIG)
    assert max_abs_rate_of_change(start, 0.25) <= stock.limits.max_accel_mps2, _explain(flight)


@pytest.fixture(scope="module", params=MODELS)
def stock_square_east(request: pytest.FixtureRequest, ardupilot: ArduPilotDist,
                      tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """The square whose first leg is east (the rover faces north), stock config, flown
    once per model for the two tests below that judge it."""
    model = str(request.param)
    return _fly_stock(ardupilot, tmp_path_factory.mktemp(f"square-east-{model}"), model,
                      SQUARE_EAST)


def test_stock_config_flies_a_square_whose_first_leg_is_not_ahead(
        stock_square_east: Flight) -> None:
    """Acceptance says "any first-leg direction": here the first leg is east, the
    rover faces north."""
    _passed_and_stopped(stock_square_east)


@pytest.fixture(scope="module", params=MODELS)
def stock_square_south(request: pytest.FixtureRequest, ardupilot: ArduPilotDist,
                       tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """The square whose first leg is behind the rover, stock config, once per model."""
    model = str(request.param)
    return _fly_stock(ardupilot, tmp_path_factory.mktemp(f"south-{model}"), model,
                      SQUARE_SOUTH)


def test_stock_config_flies_a_square_whose_first_leg_is_behind_it_back_on_the_leg(
        stock_square_south: Flight) -> None:
    """The first leg south, the rover facing north. A car backs up along an arc first
    (``path.reverse_start``; it cannot turn on the spot) and rejoins the leg; a skid
    turns onto it. Away from the waypoints the rover is on the legs (0.029 / 0.026 m
    RMS 4 m or more from them, 2026-12-25); the old start's diagonal to the first
    waypoint kept it off the whole first leg, and the forward loop before the reverse
    start cost the car 0.62 m RMS over the run (docs/ARDUPILOT.md, "The start")."""
    flight = stock_square_south
    metrics = _passed_and_stopped(flight)
    assert metrics.cross_track_rms_away_m <= 0.06, _explain(flight)
    engaged = flight.engage_s
    assert engaged is not None
    speeds = [v for v in flight.observer.speeds(flight.boot) if v.t_s >= engaged]
    backing = [v.t_s for v in speeds if v.value < -0.1]
    forward = [v.t_s for v in speeds if v.value > 0.1]
    if flight.model == "rover":  # a car backs up, once, before it drives forwards
        assert "event=reverse_start " in flight.daemon_log, _explain(flight)
        assert backing, _explain(flight)
        assert max(backing) < min(forward), _explain(flight)
    else:
        assert "event=reverse_start " not in flight.daemon_log, _explain(flight)


def test_stock_config_cross_track_is_at_most_half_of_auto_s_with_the_first_leg_behind(
        ardupilot: ArduPilotDist, tmp_path: Path, stock_square_south: Flight) -> None:
    # 2026-12-25: car 0.251 m against AUTO's 0.821 (0.31; 0.75 with the forward loop),
    # skid 0.053 against 0.154.
    _assert_half_of_auto_s_cross_track(ardupilot, tmp_path, stock_square_south, SQUARE_SOUTH)


@pytest.mark.parametrize("model", MODELS)
def test_stock_config_passes_every_lat_lon_waypoint_where_ardupilot_puts_it(
        ardupilot: ArduPilotDist, tmp_path: Path, model: str) -> None:
    """The octagon's eight waypoints as lat/lon, judged by GLOBAL_POSITION_INT: the
    daemon must drive to the point that ArduPilot's own frame calls each waypoint."""
    flight = _fly_stock(ardupilot, tmp_path, model, OCTAGON)
    assert flight.finished, _explain(flight)
    fused = [s for s in flight.observer.fused_track() if flight.engage_s is not None
             and s.t_s >= flight.engage_s]
    passed = waypoints_passed_in_order(fused, OCTAGON.waypoints_enu, PASS_M)
    assert passed == len(OCTAGON.waypoints_enu), _explain(flight)
    metrics = flight.metrics()
    assert metrics is not None
    assert metrics.stop_distance_m <= PASS_M, _explain(flight)


def test_a_lat_lon_waypoint_300_m_away_is_reached_where_ardupilots_frame_puts_it(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    """Issue 8 item 4 on the real autopilot: 300 m out, a WGS-84 tangent plane and
    ArduPilot's sphere place the waypoint 0.81 m apart at this latitude, so the daemon
    passes it within 0.3 m (judged by GLOBAL_POSITION_INT) only with ArduPilot's rule."""
    flight = _fly_stock(ardupilot, tmp_path, "rover", LONG_LEG)
    assert flight.finished, _explain(flight)
    assert flight.engage_s is not None
    fused = [s for s in flight.observer.fused_track() if s.t_s >= flight.engage_s]
    assert waypoints_passed_in_order(fused, LONG_LEG.waypoints_enu, PASS_M) == 2, (
        _explain(flight))


# The daemon's flight is the stock square the tests above judge (the same module
# fixture instance, per model), so only AUTO flies.
def test_stock_config_cross_track_on_the_square_is_at_most_half_of_auto_s(
        ardupilot: ArduPilotDist, tmp_path: Path, stock_square: Flight) -> None:
    _assert_half_of_auto_s_cross_track(ardupilot, tmp_path, stock_square, SQUARE)


def test_stock_config_cross_track_is_at_most_half_of_auto_s_with_the_first_leg_not_ahead(
        ardupilot: ArduPilotDist, tmp_path: Path, stock_square_east: Flight) -> None:
    _assert_half_of_auto_s_cross_track(ardupilot, tmp_path, stock_square_east, SQUARE_EAST)
