"""Latitude/longitude <-> local metres as ArduPilot's EKF frame has them (a sphere).

ArduPilot's local frame (LOCAL_POSITION_NED, the frame of GUIDED setpoints and of
local mission items) is its EKF origin plus metres, and the conversion is not a
WGS-84 tangent plane: ``Location::get_distance_NE`` treats the Earth as a sphere of
radius 6378100 m, in integer units of 1e-7 degree (degE7), with

    north = dlat_e7 * 0.011131884502145034 m
    east  = dlon_e7 * 0.011131884502145034 m * max(cos(mean of the two latitudes), 0.01)

and ``Location::offset`` goes the other way with the cosine taken at the mid latitude
of the offset, so the two agree (a round trip moves a point by less than one degE7
unit, about 1.1 cm). This module implements those formulas (from the formula, not from
ArduPilot's code) for both ends of the link: the daemon converts global mission items
to the frame the autopilot will call them in, and the simulator reports
GLOBAL_POSITION_INT as the autopilot would. A WGS-84 tangent plane, which the daemon
used before, puts a point 1 km north and 1 km east of the origin 2.4 m away from where
the autopilot puts it at 45 degrees latitude, 6.7 m at the equator.

Integers are degE7, as in MAVLink's ``*_INT`` messages and in ArduPilot; the
functions taking degrees round them to degE7 first, as the autopilot stores them.
Pure arithmetic (no I/O); it lives in the link layer because it is a fact of the
autopilot both ends must share.
"""

from __future__ import annotations

import math

M_PER_E7 = 0.011131884502145034  # metres per 1e-7 degree on ArduPilot's sphere
E7_PER_M = 1.0 / M_PER_E7
MIN_LONGITUDE_SCALE = 0.01  # ArduPilot's floor on cos(latitude), near the poles
_E7 = 10_000_000
_HALF_TURN_E7 = 180 * _E7
_QUARTER_TURN_E7 = 90 * _E7


def check_latlon(lat_deg: float, lon_deg: float) -> None:
    """Raise ValueError naming the bad value if a latitude/longitude is out of range."""
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"latitude must be within [-90, 90] degrees, got {lat_deg}")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"longitude must be within [-180, 180] degrees, got {lon_deg}")


def to_e7(deg: float) -> int:
    """Degrees -> degE7, rounded to the nearest unit (how MAVLink's *_INT fields carry them)."""
    return round(deg * _E7)


def longitude_scale(lat_e7: int) -> float:
    """cos(latitude), floored at 0.01: metres east per metre north for one degE7."""
    return max(math.cos(math.radians(lat_e7 / _E7)), MIN_LONGITUDE_SCALE)


def _half_toward_zero(value: int) -> int:
    # C integer division by 2 truncates toward zero; Python's // floors.
    return -((-value) // 2) if value < 0 else value // 2


def _wrap_lon_e7(lon_e7: int) -> int:
    """A longitude difference or value into [-180, 180) degrees (degE7)."""
    return (lon_e7 + _HALF_TURN_E7) % (2 * _HALF_TURN_E7) - _HALF_TURN_E7


def _limit_lat_e7(lat_e7: int) -> int:
    """A latitude past a pole folded back over it (degE7)."""
    if lat_e7 > _QUARTER_TURN_E7:
        return 2 * _QUARTER_TURN_E7 - lat_e7
    if lat_e7 < -_QUARTER_TURN_E7:
        return -2 * _QUARTER_TURN_E7 - lat_e7
    return lat_e7


def ne_from_e7(origin_lat_e7: int, origin_lon_e7: int, lat_e7: int,
               lon_e7: int) -> tuple[float, float]:
    """(north [m], east [m]) of a point from an origin, both in degE7 (get_distance_NE)."""
    mid_lat_e7 = _half_toward_zero(origin_lat_e7 + lat_e7)
    north_m = (lat_e7 - origin_lat_e7) * M_PER_E7
    east_m = _wrap_lon_e7(lon_e7 - origin_lon_e7) * M_PER_E7 * longitude_scale(mid_lat_e7)
    return north_m, east_m


def offset_e7(lat_e7: int, lon_e7: int, north_m: float, east_m: float) -> tuple[int, int]:
    """The point ``north_m``/``east_m`` from (lat_e7, lon_e7), in degE7 (Location::offset).

    Raises:
        ValueError: an offset that is not finite.
    """
    if not (math.isfinite(north_m) and math.isfinite(east_m)):
        raise ValueError(f"offset must be finite, got north {north_m} m, east {east_m} m")
    dlat_e7 = math.trunc(north_m * E7_PER_M)
    mid_lat_e7 = lat_e7 + _half_toward_zero(dlat_e7)
    dlon_e7 = math.trunc(east_m * E7_PER_M / longitude_scale(mid_lat_e7))
    return _limit_lat_e7(lat_e7 + dlat_e7), _wrap_lon_e7(lon_e7 + dlon_e7)


def latlon_to_enu(lat_deg: float, lon_deg: float, origin_lat_deg: float,
                  origin_lon_deg: float) -> tuple[float, float]:
    """A latitude/longitude [deg] -> (x east [m], y north [m]) from the origin.

    Both are rounded to degE7 first, as the autopilot stores them.
    """
    north_m, east_m = ne_from_e7(to_e7(origin_lat_deg), to_e7(origin_lon_deg),
                                 to_e7(lat_deg), to_e7(lon_deg))
    return east_m, north_m


def enu_to_latlon_e7(x_east_m: float, y_north_m: float, origin_lat_deg: float,
                     origin_lon_deg: float) -> tuple[int, int]:
    """(x east [m], y north [m]) from the origin [deg] -> (lat, lon) [degE7].

    Raises:
        ValueError: a position that is not finite.
    """
    return offset_e7(to_e7(origin_lat_deg), to_e7(origin_lon_deg), y_north_m, x_east_m)
