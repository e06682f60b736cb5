"""Corners that pass through their waypoints (neurotrack.path_corners), as claims on the path."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from neurotrack.path_corners import PASS_MAX_DEFLECTION_RAD, pass_through_plan, unit_apex
from neurotrack.waypoints import PathLimits, WaypointPath

STOCK = PathLimits(cruise_speed_mps=0.8, max_accel_mps2=0.5, max_lateral_accel_mps2=0.5,
                   max_yaw_rate_rad_s=0.8, turn_radius_m=1.0, swerve_yaw_rate_rad_s=0.05)
SQUARE = [(0.0, 0.0), (0.0, 20.0), (20.0, 20.0), (20.0, 0.0), (0.0, 0.0)]
OCTAGON = [(0.0, 0.0), (0.0, 12.0), (6.0, 18.0), (14.0, 18.0), (20.0, 12.0), (20.0, 4.0),
           (14.0, -2.0), (6.0, -2.0), (0.0, 4.0)]


def _corner(deflection_deg: float, leg_m: float = 20.0) -> list[tuple[float, float]]:
    """Leg east, then a turn by ``deflection_deg`` (left if positive), another leg."""
    d = math.radians(deflection_deg)
    return [(0.0, 0.0), (leg_m, 0.0), (leg_m + leg_m * math.cos(d), leg_m * math.sin(d))]


def _trace(path: WaypointPath, step_m: float = 0.01) -> dict[str, np.ndarray]:
    s = np.arange(0.0, path.length_m, step_m)
    geo = np.array([path.geometry_at_s(float(x)) for x in s])
    v = np.array([path.speed_at_s(float(x)) for x in s])
    return {"s": s, "x": geo[:, 0], "y": geo[:, 1], "th": geo[:, 2], "k": geo[:, 3],
            "w": v * geo[:, 3]}


def _closest(trace: dict[str, np.ndarray], point: tuple[float, float]) -> float:
    return float(np.min(np.hypot(trace["x"] - point[0], trace["y"] - point[1])))


def _reversals(w: np.ndarray, threshold: float) -> int:
    """Sign changes between values beyond +-threshold (the ArduPilot judge's count)."""
    changes, last = 0, 0
    for value in w:
        if abs(value) <= threshold:
            continue
        sign = 1 if value > 0 else -1
        changes += int(last not in (0, sign))
        last = sign
    return changes


def _polyline_distance(x: float, y: float, points: list[tuple[float, float]]) -> float:
    best = math.inf
    for (ax, ay), (bx, by) in itertools.pairwise(points):
        dx, dy = bx - ax, by - ay
        u = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(x - ax - u * dx, y - ay - u * dy))
    return best


@pytest.mark.parametrize("points", [SQUARE, OCTAGON], ids=["square", "octagon"])
def test_every_waypoint_lies_within_5_cm_of_the_path(points: list[tuple[float, float]]) -> None:
    trace = _trace(WaypointPath.build(points, STOCK))
    assert max(_closest(trace, p) for p in points[1:]) <= 0.05


@pytest.mark.parametrize("deflection_deg", [-120.0, -90.0, -45.0, -20.0, 20.0, 45.0, 90.0, 120.0])
def test_a_corner_passes_its_waypoint_whatever_its_angle_and_side(deflection_deg: float) -> None:
    points = _corner(deflection_deg)
    path = WaypointPath.build(points, STOCK)
    assert _closest(_trace(path), points[1]) <= 0.05
    # ... and the governor's point for the waypoint is that pass.
    x, y, _, _ = path.geometry_at_s(path.waypoint_s[1])
    assert math.hypot(x - points[1][0], y - points[1][1]) <= 0.05


@pytest.mark.parametrize("points", [SQUARE, OCTAGON], ids=["square", "octagon"])
def test_the_commanded_yaw_rate_never_reverses_beyond_the_swerve_rate(
        points: list[tuple[float, float]]) -> None:
    trace = _trace(WaypointPath.build(points, STOCK))
    # Every turn of these missions is to the right (negative): the only left yaw is
    # the swerve, at most its rate.
    assert float(np.max(trace["w"])) <= STOCK.swerve_yaw_rate_rad_s + 1e-4
    assert _reversals(trace["w"], threshold=0.1) == 0


def test_with_a_faster_leg_the_swerve_still_keeps_its_yaw_rate() -> None:
    limits = PathLimits(cruise_speed_mps=2.0, max_accel_mps2=0.5, max_lateral_accel_mps2=0.5,
                        max_yaw_rate_rad_s=0.8, turn_radius_m=1.0, swerve_yaw_rate_rad_s=0.05)
    trace = _trace(WaypointPath.build(SQUARE, limits))
    assert float(np.max(trace["w"])) <= 0.05 + 1e-4
    assert max(_closest(trace, p) for p in SQUARE[1:]) <= 0.05


def test_heading_and_curvature_are_continuous_through_a_pass_through_corner() -> None:
    path = WaypointPath.build(_corner(-90.0), STOCK)
    trace = _trace(path, step_m=0.002)
    dth = np.abs(np.angle(np.exp(1j * np.diff(trace["th"]))))
    dk = np.abs(np.diff(trace["k"]))
    # Largest slopes: heading <= |kappa| ds; curvature <= its clothoid slope x ds.
    assert float(np.max(dth)) <= 1.0 / STOCK.corner_radius_m * 0.002 + 1e-6
    assert float(np.max(dk)) <= 0.01  # a step would show as ~1/R = 1.0
    assert float(np.max(np.abs(trace["k"]))) == pytest.approx(1.0 / STOCK.corner_radius_m,
                                                               rel=1e-3)


def test_away_from_the_corners_the_path_is_on_the_legs() -> None:
    trace = _trace(WaypointPath.build(SQUARE, STOCK), step_m=0.05)
    far = [i for i in range(len(trace["s"]))
           if min(math.hypot(trace["x"][i] - wx, trace["y"][i] - wy) for wx, wy in SQUARE) >= 4.5]
    assert far
    assert max(_polyline_distance(trace["x"][i], trace["y"][i], SQUARE) for i in far) <= 1e-3


def test_a_corner_on_a_leg_too_short_for_the_swerve_still_passes_its_waypoint() -> None:
    """The ArduPilot tier's ell: 30 m north, 10 m east, a car's 1.3 m corner at 0.8 m/s.
    The 0.04 rad/s swerve (R2 = 20 m) needs more than half of the 10 m leg: the corner
    gets one twice as tight, not the rounded fillet that misses by 0.57 m."""
    car = PathLimits(**{**_fields(STOCK), "turn_radius_m": 1.3, "swerve_yaw_rate_rad_s": 0.04})
    ell = [(0.0, 0.0), (0.0, 30.0), (10.0, 30.0)]
    trace = _trace(WaypointPath.build(ell, car))
    assert _closest(trace, ell[1]) <= 0.05
    # The turn is to the right (negative): the left yaw is the swerve, at most twice its rate.
    assert 0.04 < float(np.max(trace["w"])) <= 2 * 0.04 + 1e-4
    assert float(np.max(np.abs(np.diff(trace["k"])))) <= 0.01


def test_a_corner_without_room_keeps_the_rounded_fillet_and_stays_smooth() -> None:
    zigzag = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (4.0, 2.0), (4.0, 4.0)]
    path = WaypointPath.build(zigzag, STOCK)
    trace = _trace(path, step_m=0.002)
    assert float(np.max(np.abs(np.diff(trace["k"])))) <= 0.01
    plain = _trace(WaypointPath.build(
        zigzag, PathLimits(**{**_fields(STOCK), "swerve_yaw_rate_rad_s": 0.0})), step_m=0.002)
    assert path.length_m == pytest.approx(float(plain["s"][-1]), abs=0.01)


def _fields(limits: PathLimits) -> dict[str, object]:
    return {name: getattr(limits, name) for name in PathLimits.__dataclass_fields__}


def test_without_a_swerve_rate_a_90_degree_corner_is_rounded_inside_its_waypoint() -> None:
    plain = PathLimits(**{**_fields(STOCK), "swerve_yaw_rate_rad_s": 0.0})
    trace = _trace(WaypointPath.build(_corner(90.0), plain))
    miss = _closest(trace, (20.0, 0.0))
    assert miss == pytest.approx(unit_apex(math.pi / 2) * plain.corner_radius_m, abs=0.01)
    assert float(np.min(trace["w"])) >= -1e-12  # a left turn only: no swerve


def test_a_plan_exists_up_to_the_largest_deflection_and_not_beyond() -> None:
    assert pass_through_plan(PASS_MAX_DEFLECTION_RAD, 1.0, 16.0, 10.0) is not None
    assert pass_through_plan(PASS_MAX_DEFLECTION_RAD + 0.01, 1.0, 16.0, 10.0) is None
    assert pass_through_plan(math.pi / 2, 1.0, 16.0, 1.0) is None  # no room on a 2 m leg


def test_a_negative_swerve_rate_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="swerve_yaw_rate_rad_s"):
        PathLimits(swerve_yaw_rate_rad_s=-0.1)


@pytest.mark.parametrize(("steering", "radius_m"), [(None, 1.3), ("car", 1.3), ("skid", 0.8)])
def test_a_skid_s_corners_get_its_own_radius_and_anything_else_the_turn_radius(
        steering: str | None, radius_m: float) -> None:
    limits = PathLimits(**{**_fields(STOCK), "turn_radius_m": 1.3, "skid_turn_radius_m": 0.8})
    assert limits.for_steering(steering).corner_radius_m == radius_m
    plain = PathLimits(**{**_fields(STOCK), "turn_radius_m": 1.3})
    assert plain.for_steering(steering).corner_radius_m == 1.3  # no skid radius: the same


@pytest.mark.parametrize(("steering", "radius_m"), [(None, 1.3), ("skid", 0.8)])
def test_the_daemon_builds_a_skid_s_corners_with_the_skid_radius(
        steering: str | None, radius_m: float) -> None:
    from neurotrack.service.control.reference import MissionReference

    from neurotrack.geometry import Pose

    limits = PathLimits(**{**_fields(STOCK), "turn_radius_m": 1.3, "skid_turn_radius_m": 0.8})
    ref = MissionReference(limits, max_lead_m=1.0)
    ref.steering = steering
    ref.set_mission(SQUARE[1:], 0, keep_driving=False)
    assert ref.begin(Pose(0.0, 0.0, math.radians(90.0)), resume=False) is None
    gov = ref.governor
    assert gov is not None
    trace = _trace(gov.path, step_m=0.02)
    assert float(np.max(np.abs(trace["k"]))) == pytest.approx(1.0 / radius_m, rel=1e-3)
    assert max(_closest(trace, p) for p in SQUARE[1:]) <= 0.05


@pytest.mark.parametrize(("steering", "cruise_mps", "passes"), [
    (None, 0.8, True), ("car", 1.8, True), ("car", 2.0, False), (None, 2.0, False),
    ("skid", 2.0, True)])
def test_a_car_s_corners_pass_through_up_to_the_speed_set_and_are_rounded_above_it(
        steering: str | None, cruise_mps: float, passes: bool) -> None:
    # path.pass_through_max_speed_mps (stock 1.8): at 2.0 m/s ArduPilot's SITL car
    # rounding its corners was 0.079 m RMS from the legs against AUTO's 0.169 (worst miss
    # 0.62 m against 0.69), passing through them 0.186 m. A skid's pass through always.
    limits = PathLimits(**{**_fields(STOCK), "cruise_speed_mps": cruise_mps,
                           "pass_through_max_speed_mps": 1.8}).for_steering(steering)
    square = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]
    path = WaypointPath.build(square, limits, 0.0, 0.0)
    corner = path.geometry_at_s(path.waypoint_s[1])
    miss = math.hypot(corner[0] - 20.0, corner[1] - 0.0)
    if passes:
        assert miss < 0.05
    else:
        assert miss == pytest.approx(0.44 * limits.corner_radius_m, rel=0.1)


def test_a_bad_pass_through_speed_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="pass_through_max_speed_mps"):
        PathLimits(pass_through_max_speed_mps=0.0)
