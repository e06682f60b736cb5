"""The ArduPilot tier's judge: pure metrics of a driven track against a mission.

Geometry in the cases below is ENU metres (x east, y north).
"""

from __future__ import annotations

import math

import pytest

from tests.ardupilot.judge import (
    LOCATION_SCALING_FACTOR,
    GeoPoint,
    RateSample,
    Sample,
    cross_track_m,
    cross_track_rms_m,
    enu_from_geo,
    first_motion_s,
    forward_speed_mps,
    geo_from_enu,
    max_abs_rate_of_change,
    max_window_speed_mps,
    mission_end_s,
    run_metrics,
    sign_changes,
    stop_distance_m,
    waypoint_misses_m,
    waypoints_passed_in_order,
)

#   (0,10) +-----------+ (10,10)
#          |           |
#    (0,0) +-----------+ (10,0)     the square, counter-clockwise from (0,0)
SQUARE = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0)]


def _line(points: list[tuple[float, float]], dt: float = 1.0) -> list[Sample]:
    return [Sample(i * dt, x, y) for i, (x, y) in enumerate(points)]


def test_one_e7_degree_of_latitude_is_ardupilots_scaling_factor_north() -> None:
    origin = GeoPoint(-35.0, 149.0)
    east, north = enu_from_geo(origin, GeoPoint(-35.0 + 1e-7, 149.0))
    assert north == pytest.approx(LOCATION_SCALING_FACTOR, rel=1e-9)
    assert east == 0.0


def test_east_is_scaled_by_the_cosine_of_the_mean_latitude() -> None:
    origin = GeoPoint(60.0, 10.0)
    east, _ = enu_from_geo(origin, GeoPoint(60.0, 10.001))
    assert east == pytest.approx(1e4 * LOCATION_SCALING_FACTOR * 0.5, rel=1e-9)


def test_near_a_pole_the_east_scale_never_drops_below_one_hundredth() -> None:
    origin = GeoPoint(89.9999, 0.0)
    east, _ = enu_from_geo(origin, GeoPoint(89.9999, 1e-7))
    assert east == pytest.approx(LOCATION_SCALING_FACTOR * 0.01, rel=1e-6)


@pytest.mark.parametrize("lat", [0.0, 45.0, 60.0, -35.36])
def test_offset_then_distance_returns_the_offset(lat: float) -> None:
    origin = GeoPoint(lat, 149.0)
    for east, north in [(1000.0, 0.0), (0.0, 1000.0), (-700.0, 700.0), (3.2, -0.4)]:
        back = enu_from_geo(origin, geo_from_enu(origin, east, north))
        assert back == pytest.approx((east, north), abs=0.006)  # degE7 rounding


def test_cross_track_is_the_distance_to_the_nearest_leg() -> None:
    assert cross_track_m(5.0, 0.3, SQUARE) == pytest.approx(0.3)
    assert cross_track_m(5.0, 5.0, SQUARE) == pytest.approx(5.0)
    assert cross_track_m(11.0, -1.0, SQUARE) == pytest.approx(math.sqrt(2.0))  # past a corner


def test_cross_track_rms_away_from_waypoints_drops_the_corners() -> None:
    #  a track that cuts the corner at (10,0) by 1 m, straight elsewhere
    track = _line([(2.0, 0.0), (5.0, 0.0), (9.0, 1.0), (6.0, 0.0)])
    assert cross_track_rms_m(track, SQUARE) == pytest.approx(math.sqrt(1.0 / 4.0))
    assert cross_track_rms_m(track, SQUARE, away_from_waypoints_m=4.0) == pytest.approx(0.0)


def test_waypoint_miss_is_the_closest_approach() -> None:
    track = _line([(0.0, 0.0), (9.8, 0.1), (10.0, 9.5), (0.2, 10.0)])
    misses = waypoint_misses_m(track, SQUARE[1:4])
    assert misses == pytest.approx([math.hypot(0.2, 0.1), 0.5, 0.2])


def test_waypoints_count_as_passed_only_in_order() -> None:
    # visits the third waypoint first, then the first: only the first counts
    track = _line([(10.0, 10.0), (10.0, 0.0)])
    assert waypoints_passed_in_order(track, SQUARE[1:4], radius_m=0.3) == 1


def test_stop_distance_is_from_the_final_position() -> None:
    track = _line([(0.0, 0.0), (3.0, 4.0), (0.3, 0.4)])
    assert stop_distance_m(track, (0.0, 0.0)) == pytest.approx(0.5)


def test_first_motion_is_the_first_sample_five_cm_from_the_engage_position() -> None:
    track = _line([(0.0, 0.0), (0.0, 0.0), (0.01, 0.0), (0.06, 0.0), (1.0, 0.0)])
    assert first_motion_s(track, engage_s=1.0) == 3.0
    assert first_motion_s(_line([(0.0, 0.0)] * 5), engage_s=0.0) is None


def test_mission_end_is_the_last_sample_away_from_the_final_position() -> None:
    track = _line([(0.0, 0.0), (5.0, 0.0), (9.9, 0.0), (9.99, 0.0), (10.0, 0.0)])
    assert mission_end_s(track) == 2.0


def test_yaw_rate_reversals_inside_the_band_are_not_counted() -> None:
    values = [0.2, 0.05, -0.05, 0.2, -0.3, -0.09, 0.09, -0.2, 0.5]
    rates = [RateSample(float(i), v) for i, v in enumerate(values)]
    assert sign_changes(rates, 0.1) == 2  # +0.2 -> -0.3, and -0.2 -> +0.5


def test_rate_of_change_is_taken_over_the_span_not_per_sample() -> None:
    # 1 cm/s quantisation steps every 0.05 s would read 0.2 m/s^2 per sample
    speeds = [RateSample(0.05 * i, 0.01 * (i % 2)) for i in range(40)]
    assert max_abs_rate_of_change(speeds, span_s=0.25) == pytest.approx(0.04, abs=1e-9)
    ramp = [RateSample(0.05 * i, 0.5 * 0.05 * i) for i in range(40)]
    assert max_abs_rate_of_change(ramp, span_s=0.25) == pytest.approx(0.5)


def test_forward_speed_is_the_velocity_along_the_heading() -> None:
    assert forward_speed_mps(0.0, 1.0, math.pi / 2) == pytest.approx(1.0)  # east, facing east
    assert forward_speed_mps(1.0, 0.0, math.pi) == pytest.approx(-1.0)  # reversing north


def test_run_metrics_of_a_perfect_square_run() -> None:
    pts = [(0.0, 0.0)] * 3 + [(x, 0.0) for x in range(1, 11)] + [(10.0, y) for y in range(1, 11)]
    pts += [(x, 10.0) for x in range(9, -1, -1)] + [(0.0, y) for y in range(9, -1, -1)]
    pts += [(0.0, 0.0)] * 3
    track = _line([(float(x), float(y)) for x, y in pts])
    speeds = [RateSample(s.t_s, 1.0) for s in track]
    metrics = run_metrics(track, [], speeds, SQUARE, engage_s=1.0)
    assert metrics.cross_track_rms_m == 0.0
    assert metrics.worst_waypoint_miss_m == 0.0
    assert metrics.stop_distance_m == 0.0
    assert metrics.engage_to_motion_s == 2.0  # the first step away is at t = 3
    assert metrics.mission_time_s == len(pts) - 5 - 1.0
    assert metrics.waypoints_passed == 4
    assert metrics.max_abs_dv_dt_mps2 == 0.0
    # Driven until the mission's end, the last sample away from the final position,
    # (0, 1) at t = 41: 39 of the 40 m; moving from t = 3.
    assert metrics.distance_m == pytest.approx(39.0)
    assert metrics.moving_speed_mps == pytest.approx(39.0 / 38.0)


def test_window_speed_does_not_read_position_steps_as_speed() -> None:
    # standing still, but the position flips by one 1.1 cm step every 0.05 s
    jitter = [Sample(0.05 * i, 0.011 * (i % 2), 0.0) for i in range(100)]
    assert max_window_speed_mps(jitter, span_s=1.0) <= 0.011 + 1e-9  # not 0.22 m/s
    moving = [Sample(0.05 * i, 0.2 * 0.05 * i, 0.0) for i in range(100)]
    assert max_window_speed_mps(moving, span_s=1.0) == pytest.approx(0.2)
