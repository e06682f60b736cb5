"""Lat/lon <-> local metres as ArduPilot's EKF frame has them (neurotrack.link.geodesy).

The reference values are computed here from ArduPilot's formula (Location::get_distance_NE
and Location::offset: a sphere, 0.011131884502145034 m per 1e-7 degree, east scaled by
cos(latitude)), independently of the code under test. 1 km legs north and east at
latitude 0, 45 and 60 degrees, both ways and round trip.
"""

from __future__ import annotations

import math

import pytest

from neurotrack.link.geodesy import (
    check_latlon,
    enu_to_latlon_e7,
    latlon_to_enu,
    ne_from_e7,
    offset_e7,
    to_e7,
)

SCALE = 0.011131884502145034  # m per degE7 (ArduPilot's LOCATION_SCALING_FACTOR)
UNIT_M = SCALE  # one degE7 of latitude [m]: how close a round trip must come back
LATITUDES = [0.0, 45.0, 60.0]
LEGS = [(1000.0, 0.0), (0.0, 1000.0), (1000.0, 1000.0), (-1000.0, -1000.0)]  # north, east [m]


def _cos_deg(lat_e7: float) -> float:
    return max(math.cos(lat_e7 * 1e-7 * math.pi / 180.0), 0.01)


def _reference_offset(lat_e7: int, lon_e7: int, north_m: float, east_m: float) -> tuple[int, int]:
    """The point north/east of (lat, lon), by the formula: cos at the mid latitude."""
    dlat = int(north_m / SCALE)  # C truncation toward zero
    mid = lat_e7 + int(dlat / 2)
    dlon = int(east_m / SCALE / _cos_deg(mid))
    return lat_e7 + dlat, lon_e7 + dlon


def _reference_ne(lat1: int, lon1: int, lat2: int, lon2: int) -> tuple[float, float]:
    """North/east from point 1 to point 2, by the formula: cos of the mean latitude."""
    return (lat2 - lat1) * SCALE, (lon2 - lon1) * SCALE * _cos_deg(int((lat1 + lat2) / 2))


def _wgs84_tangent_plane(lat: float, lon: float, lat0: float, lon0: float) -> tuple[float, float]:
    """(north, east) [m] by the conversion the daemon used before: WGS-84 radii at lat0."""
    a, e2 = 6378137.0, 6.69437999014e-3
    phi = math.radians(lat0)
    d = math.sqrt(1.0 - e2 * math.sin(phi) ** 2)
    meridian, normal = a * (1.0 - e2) / d**3, a / d
    return math.radians(lat - lat0) * meridian, math.radians(lon - lon0) * normal * math.cos(phi)


@pytest.mark.parametrize("lat_deg", LATITUDES)
@pytest.mark.parametrize(("north_m", "east_m"), LEGS)
def test_an_offset_lands_where_ardupilots_formula_puts_it(lat_deg: float, north_m: float,
                                                           east_m: float) -> None:
    origin = (to_e7(lat_deg), to_e7(8.545594))
    assert offset_e7(*origin, north_m, east_m) == _reference_offset(*origin, north_m, east_m)


@pytest.mark.parametrize("lat_deg", LATITUDES)
@pytest.mark.parametrize(("north_m", "east_m"), LEGS)
def test_a_distance_is_ardupilots_get_distance_ne(lat_deg: float, north_m: float,
                                                  east_m: float) -> None:
    origin = (to_e7(lat_deg), to_e7(8.545594))
    point = _reference_offset(*origin, north_m, east_m)
    assert ne_from_e7(*origin, *point) == pytest.approx(_reference_ne(*origin, *point),
                                                        abs=1e-9)


@pytest.mark.parametrize("lat_deg", LATITUDES)
@pytest.mark.parametrize(("north_m", "east_m"), LEGS)
def test_a_round_trip_comes_back_within_one_degE7(lat_deg: float, north_m: float,
                                                  east_m: float) -> None:
    origin = (to_e7(lat_deg), to_e7(-120.0))
    north, east = ne_from_e7(*origin, *offset_e7(*origin, north_m, east_m))
    assert north == pytest.approx(north_m, abs=UNIT_M)
    assert east == pytest.approx(east_m, abs=UNIT_M)


@pytest.mark.parametrize(("lat_deg", "wgs84_error_m"), [(0.0, 6.7), (45.0, 2.4)])
def test_the_old_wgs84_plane_was_metres_off_where_this_is_centimetres(
        lat_deg: float, wgs84_error_m: float) -> None:
    # The point ArduPilot calls 1 km north and 1 km east of its origin.
    lat_e7, lon_e7 = _reference_offset(to_e7(lat_deg), 0, 1000.0, 1000.0)
    north_old, east_old = _wgs84_tangent_plane(lat_e7 * 1e-7, lon_e7 * 1e-7, lat_deg, 0.0)
    assert math.hypot(north_old - 1000.0, east_old - 1000.0) == pytest.approx(wgs84_error_m,
                                                                               abs=0.05)
    x_east, y_north = latlon_to_enu(lat_e7 * 1e-7, lon_e7 * 1e-7, lat_deg, 0.0)
    assert math.hypot(y_north - 1000.0, x_east - 1000.0) < 2 * UNIT_M


def test_enu_to_latlon_is_the_offset_in_enu_order() -> None:
    # x east, y north in; (lat, lon) degE7 out, as GLOBAL_POSITION_INT carries them.
    assert enu_to_latlon_e7(30.0, 40.0, -35.363262, 149.165237) == _reference_offset(
        to_e7(-35.363262), to_e7(149.165237), 40.0, 30.0)


def test_longitude_differences_wrap_across_the_antimeridian() -> None:
    west, east = to_e7(179.9999), to_e7(-179.9999)
    north_m, east_m = ne_from_e7(0, west, 0, east)
    assert north_m == 0.0
    assert east_m == pytest.approx(2000 * SCALE, abs=1e-9)  # 0.0002 deg east, not 359.9998 west
    assert offset_e7(0, east, 0.0, -2000 * SCALE) == (0, west)


def test_near_a_pole_the_east_scale_is_floored_at_one_percent() -> None:
    near_pole = to_e7(89.99999)
    _, east_m = ne_from_e7(near_pole, 0, near_pole, 100)
    assert east_m == pytest.approx(100 * SCALE * 0.01)


@pytest.mark.parametrize(("lat", "lon"), [(91.0, 0.0), (0.0, 181.0), (math.nan, 0.0)])
def test_an_impossible_latitude_or_longitude_is_refused(lat: float, lon: float) -> None:
    with pytest.raises(ValueError, match=r"latitude|longitude"):
        check_latlon(lat, lon)


def test_a_non_finite_offset_is_refused() -> None:
    with pytest.raises(ValueError, match="finite"):
        offset_e7(0, 0, math.inf, 0.0)
