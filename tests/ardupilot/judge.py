"""The judge: what a run did, computed from ArduPilot's own reports alone.

Pure functions over samples the test tier and ``benchmarks/bench_ardupilot.py``
record from ArduPilot SITL on a connection of their own: SIMSTATE (the simulator's
true position and body rates) and GLOBAL_POSITION_INT (the EKF's position and
velocity). Nothing here reads the daemon's view of the run.

Positions are turned into local metres around the EKF origin with ArduPilot's own
rule (``Location::get_distance_NE``: a sphere, 0.011131884502145034 m per 1e-7
degree, east scaled by max(cos(mean latitude), 0.01); facts in
``../shared/ardupilot/README.md``). That conversion is written here again on
purpose, from the published constants rather than imported from the daemon: the
daemon's geodesy is among the things being judged. Local frame: ENU, x east,
y north [m], as everywhere in neurotrack.

Definitions, all on ArduPilot's boot clock [s]:

* cross-track error: distance of a true position to the mission polyline (the
  straight legs between consecutive waypoints, starting at the first one).
* away-from-waypoints cross-track: the same over the samples 4 m or more from
  every waypoint (the straight parts of the legs, where corner rounding does not
  count).
* waypoint miss: the closest the true track came to a waypoint [m].
* stop distance: the final true position's distance to the last waypoint [m].
* engage: the first instant at which the vehicle was armed in the driving mode
  (GUIDED for the daemon, AUTO for ArduPilot's own navigation).
* first motion: the first instant after engage at which the true position was
  ``MOTION_M`` or more from where it was at engage.
* mission end: the last instant at which the true position was ``MOTION_M`` or
  more from the final position (after it, the rover stood still).
* yaw-rate sign changes: reversals of the true yaw rate (SIMSTATE zgyro) between
  values beyond +-``threshold`` (a hysteresis: wobbles inside the band do not count).
* max |dv/dt|: the largest change of forward speed (GLOBAL_POSITION_INT velocity
  on its heading) over ``span_s`` [s], divided by the span; the span keeps the
  1 cm/s quantisation of the message from posing as acceleration.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

# ArduPilot Location: metres per 1e-7 degree on its sphere (LOCATION_SCALING_FACTOR)
LOCATION_SCALING_FACTOR = 0.011131884502145034
MOTION_M = 0.05  # [m] displacement that counts as motion (SITL GPS/EKF noise is mm)
AWAY_FROM_WAYPOINTS_M = 4.0


@dataclass(frozen=True, slots=True)
class GeoPoint:
    """A latitude/longitude [deg]."""

    lat_deg: float
    lon_deg: float


@dataclass(frozen=True, slots=True)
class Sample:
    """One true (or EKF) position on ArduPilot's clock: ENU metres around the origin."""

    t_s: float
    x_m: float
    y_m: float


@dataclass(frozen=True, slots=True)
class RateSample:
    """A scalar on ArduPilot's clock (yaw rate [rad/s], forward speed [m/s])."""

    t_s: float
    value: float


def _longitude_scale(lat_deg: float) -> float:
    return max(math.cos(math.radians(lat_deg)), 0.01)


def enu_from_geo(origin: GeoPoint, point: GeoPoint) -> tuple[float, float]:
    """ENU offset (east, north) [m] of ``point`` from ``origin``, as ArduPilot's EKF has it.

    ``Location::get_distance_NE``: differences of the integer degE7 values ArduPilot
    works in, times the scaling factor, east scaled by the cosine of the mean
    latitude (at least 0.01).
    """
    dlat_e7 = round(point.lat_deg * 1e7) - round(origin.lat_deg * 1e7)
    dlon_e7 = round(point.lon_deg * 1e7) - round(origin.lon_deg * 1e7)
    mean_lat = 0.5 * (point.lat_deg + origin.lat_deg)
    north = dlat_e7 * LOCATION_SCALING_FACTOR
    east = dlon_e7 * LOCATION_SCALING_FACTOR * _longitude_scale(mean_lat)
    return east, north


def geo_from_enu(origin: GeoPoint, east_m: float, north_m: float) -> GeoPoint:
    """The point ``east_m``, ``north_m`` from ``origin`` (``Location::offset``).

    The latitude step first, then the longitude step scaled at the mid latitude
    (the mean of the origin's and the new latitude), which makes it the inverse of
    :func:`enu_from_geo` up to the degE7 rounding (< 6 mm).
    """
    dlat_e7 = north_m / LOCATION_SCALING_FACTOR
    lat = origin.lat_deg + dlat_e7 * 1e-7
    mid_lat = 0.5 * (origin.lat_deg + lat)
    dlon_e7 = east_m / (LOCATION_SCALING_FACTOR * _longitude_scale(mid_lat))
    return GeoPoint(lat, origin.lon_deg + dlon_e7 * 1e-7)


def _segment_distance(px: float, py: float, a: tuple[float, float],
                      b: tuple[float, float]) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    length2 = dx * dx + dy * dy
    s = 0.0 if length2 == 0.0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / length2))
    return math.hypot(px - (ax + s * dx), py - (ay + s * dy))


def cross_track_m(x: float, y: float, waypoints: Sequence[tuple[float, float]]) -> float:
    """Distance [m] of (x, y) to the polyline through ``waypoints`` (ENU)."""
    if len(waypoints) == 1:
        return math.hypot(x - waypoints[0][0], y - waypoints[0][1])
    return min(_segment_distance(x, y, a, b) for a, b in itertools.pairwise(waypoints))


def rms(values: Sequence[float]) -> float:
    """Root mean square; NaN for no values."""
    if not values:
        return math.nan
    return math.sqrt(sum(v * v for v in values) / len(values))


def cross_track_rms_m(track: Sequence[Sample], waypoints: Sequence[tuple[float, float]],
                      *, away_from_waypoints_m: float = 0.0) -> float:
    """RMS cross-track error [m], over samples at least ``away_from_waypoints_m`` from
    every waypoint (0: all samples)."""
    errors = [cross_track_m(s.x_m, s.y_m, waypoints) for s in track
              if all(math.hypot(s.x_m - wx, s.y_m - wy) >= away_from_waypoints_m
                     for wx, wy in waypoints)]
    return rms(errors)


def waypoint_misses_m(track: Sequence[Sample],
                      waypoints: Sequence[tuple[float, float]]) -> list[float]:
    """For each waypoint, the closest the track came to it [m] (inf for no track)."""
    return [min((math.hypot(s.x_m - wx, s.y_m - wy) for s in track), default=math.inf)
            for wx, wy in waypoints]


def waypoints_passed_in_order(track: Sequence[Sample], waypoints: Sequence[tuple[float, float]],
                              radius_m: float) -> int:
    """How many waypoints the track passed within ``radius_m`` of, in order."""
    passed = 0
    for s in track:
        if passed == len(waypoints):
            break
        wx, wy = waypoints[passed]
        if math.hypot(s.x_m - wx, s.y_m - wy) <= radius_m:
            passed += 1
    return passed


def stop_distance_m(track: Sequence[Sample], last_waypoint: tuple[float, float]) -> float:
    """The final position's distance to ``last_waypoint`` [m]."""
    end = track[-1]
    return math.hypot(end.x_m - last_waypoint[0], end.y_m - last_waypoint[1])


def first_motion_s(track: Sequence[Sample], engage_s: float,
                   motion_m: float = MOTION_M) -> float | None:
    """The first time at or after ``engage_s`` the rover was ``motion_m`` from its
    position at engage; None if it never moved."""
    after = [s for s in track if s.t_s >= engage_s]
    if not after:
        return None
    x0, y0 = after[0].x_m, after[0].y_m
    for s in after:
        if math.hypot(s.x_m - x0, s.y_m - y0) >= motion_m:
            return s.t_s
    return None


def mission_end_s(track: Sequence[Sample], motion_m: float = MOTION_M) -> float | None:
    """The last time the rover was ``motion_m`` or more from its final position; None if
    it never was (it did not move)."""
    end = track[-1]
    for s in reversed(track):
        if math.hypot(s.x_m - end.x_m, s.y_m - end.y_m) >= motion_m:
            return s.t_s
    return None


def sign_changes(rates: Sequence[RateSample], threshold: float) -> int:
    """Reversals between values above +threshold and below -threshold."""
    changes = 0
    last_sign = 0
    for r in rates:
        if abs(r.value) <= threshold:
            continue
        sign = 1 if r.value > 0.0 else -1
        if last_sign and sign != last_sign:
            changes += 1
        last_sign = sign
    return changes


def max_abs_rate_of_change(series: Sequence[RateSample], span_s: float) -> float:
    """max |value(t + span) - value(t)| / span over the series (0 for fewer than 2 samples).

    Each sample is compared with the first sample at least ``span_s`` later, and the
    difference divided by their actual spacing.
    """
    best = 0.0
    j = 0
    for i, a in enumerate(series):
        j = max(j, i + 1)
        while j < len(series) and series[j].t_s - a.t_s < span_s:
            j += 1
        if j == len(series):
            break
        b = series[j]
        best = max(best, abs(b.value - a.value) / (b.t_s - a.t_s))
    return best


def max_window_speed_mps(track: Sequence[Sample], span_s: float) -> float:
    """The fastest the rover went, as displacement over at least ``span_s`` [m/s].

    Each sample is compared with the first one at least ``span_s`` later; over a
    long enough span the 1e-7 degree (1.1 cm) steps of SIMSTATE do not read as speed.
    0 for a track shorter than the span.
    """
    best = 0.0
    j = 0
    for i, a in enumerate(track):
        j = max(j, i + 1)
        while j < len(track) and track[j].t_s - a.t_s < span_s:
            j += 1
        if j == len(track):
            break
        b = track[j]
        best = max(best, math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) / (b.t_s - a.t_s))
    return best


def forward_speed_mps(vn_mps: float, ve_mps: float, yaw_rad: float) -> float:
    """Ground velocity (north, east) projected on the heading (clockwise from north)."""
    return vn_mps * math.cos(yaw_rad) + ve_mps * math.sin(yaw_rad)


def window(samples: Sequence[Sample], start_s: float, end_s: float) -> list[Sample]:
    """The samples with start_s <= t <= end_s."""
    return [s for s in samples if start_s <= s.t_s <= end_s]


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """One run's table column (benchmarks/bench_ardupilot.py, the tier's verdicts)."""

    cross_track_rms_m: float
    cross_track_rms_away_m: float
    worst_waypoint_miss_m: float
    stop_distance_m: float
    mission_time_s: float | None
    engage_to_motion_s: float | None
    yaw_rate_sign_changes: int
    max_abs_dv_dt_mps2: float
    waypoints_passed: int
    distance_m: float  # true track length from engage to the mission's end
    moving_speed_mps: float | None  # distance over the time from first motion to the end


def track_length_m(track: Sequence[Sample]) -> float:
    """The length of a track [m], sample to sample."""
    return sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(track))


def run_metrics(track: Sequence[Sample], yaw_rates: Sequence[RateSample],
                speeds: Sequence[RateSample], waypoints: Sequence[tuple[float, float]],
                engage_s: float, *, pass_radius_m: float = 0.3,
                yaw_rate_threshold: float = 0.1, accel_span_s: float = 0.25) -> RunMetrics:
    """The metrics of one run from engage to the end of the recording.

    ``waypoints`` are the driven ones, the first being where the path starts (the
    rover's start, home); its miss is not counted.
    """
    run = [s for s in track if s.t_s >= engage_s]
    if not run:
        raise ValueError(f"no true position at or after engage (t = {engage_s:.2f} s)")
    moved = first_motion_s(run, engage_s)
    end = mission_end_s(run)
    driven = waypoints[1:] if len(waypoints) > 1 else waypoints
    span_end = end if end is not None else run[-1].t_s
    distance = track_length_m(window(run, engage_s, span_end))
    return RunMetrics(
        cross_track_rms_m=cross_track_rms_m(window(run, engage_s, span_end), waypoints),
        cross_track_rms_away_m=cross_track_rms_m(
            window(run, engage_s, span_end), waypoints,
            away_from_waypoints_m=AWAY_FROM_WAYPOINTS_M),
        worst_waypoint_miss_m=max(waypoint_misses_m(run, driven)),
        stop_distance_m=stop_distance_m(run, waypoints[-1]),
        mission_time_s=None if end is None else end - engage_s,
        engage_to_motion_s=None if moved is None else moved - engage_s,
        yaw_rate_sign_changes=sign_changes(
            [r for r in yaw_rates if engage_s <= r.t_s <= span_end], yaw_rate_threshold),
        max_abs_dv_dt_mps2=max_abs_rate_of_change(
            [v for v in speeds if engage_s <= v.t_s <= span_end], accel_span_s),
        waypoints_passed=waypoints_passed_in_order(run, driven, pass_radius_m),
        distance_m=distance,
        moving_speed_mps=(None if end is None or moved is None or end <= moved
                          else distance / (end - moved)),
    )
