"""The demo's verdict: did the rover really drive the mission, judged from ground truth.

The check uses the simulator's ground-truth log (where the rover actually was), not
the daemon's belief, so a daemon that misreads its pose cannot pass it:

* every waypoint was passed within :data:`WAYPOINT_TOLERANCE_M` (the closest the
  true path came to it);
* the rover came to rest (|v| below :data:`REST_SPEED_MPS`) within
  :data:`FINAL_TOLERANCE_M` of the last waypoint.

The daemon's run log adds the tracking-quality and timing metrics of the table
(cross-track and position error while tracking, control period, compute time).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .logfiles import FloatArray, LogTable

#: How close the true path must come to every waypoint [m]. Corners are rounded by
#: the path planner (turn radius 1 m by default), which cuts a corner of deflection
#: d by about r (1 / cos(d / 2) - 1): 0.15 m at 60 deg; the demo mission keeps its
#: turns at or below that so the tolerance measures tracking, not rounding.
WAYPOINT_TOLERANCE_M = 0.5
#: How close to the last waypoint the rover must stop [m].
FINAL_TOLERANCE_M = 0.25
#: Below this true speed the rover counts as stopped [m/s].
REST_SPEED_MPS = 0.05


@dataclass(frozen=True)
class WaypointPass:
    """How close the true path came to one waypoint.

    Attributes:
        index: the waypoint's mission item number (its seq, as ground stations and the
            daemon's "reached item N" count; the demo's mission has no home item).
        x, y: the waypoint (ENU) [m].
        miss_m: smallest distance between the true path and the waypoint [m].
        t_s: simulated time of that closest approach [s].
    """

    index: int
    x: float
    y: float
    miss_m: float
    t_s: float

    @property
    def ok(self) -> bool:
        """Passed within the tolerance."""
        return self.miss_m <= WAYPOINT_TOLERANCE_M


@dataclass(frozen=True)
class Verdict:
    """The outcome of the accuracy check, with the table's metrics.

    Attributes:
        passes: one entry per waypoint.
        final_distance_m: distance of the final true position from the last waypoint [m].
        final_speed_mps: true speed at the end of the log [m/s].
        metrics: (name, value, unit) rows for the table, in order.
        failures: human-readable reasons the check failed (empty = passed).
    """

    passes: tuple[WaypointPass, ...]
    final_distance_m: float
    final_speed_mps: float
    metrics: tuple[tuple[str, float, str], ...]
    failures: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """Every check passed."""
        return not self.failures


def _segment_distances(px: FloatArray, py: FloatArray, x: float, y: float) -> FloatArray:
    """Distance from (x, y) to each segment of the polyline (px, py) [m]."""
    ax, ay, bx, by = px[:-1], py[:-1], px[1:], py[1:]
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(length2 > 0.0, ((x - ax) * dx + (y - ay) * dy) / length2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.asarray(np.hypot(ax + u * dx - x, ay + u * dy - y), dtype=np.float64)


def waypoint_passes(
    truth: LogTable, waypoints_xy: Sequence[tuple[float, float]]
) -> list[WaypointPass]:
    """Closest approach of the true path to every waypoint, in mission order.

    Waypoint i is searched for only from the closest approach to waypoint i-1 on,
    so a path that crosses itself cannot pass a late waypoint early. Distances are
    to the segments between logged positions, not just to the samples.
    """
    t, px, py = truth.col("t"), truth.col("x"), truth.col("y")
    result = []
    start = 0
    for i, (x, y) in enumerate(waypoints_xy):
        seg_x, seg_y = px[start:], py[start:]
        if len(seg_x) >= 2:
            dist = _segment_distances(seg_x, seg_y, x, y)
        else:
            dist = np.hypot(seg_x - x, seg_y - y)
        k = start + int(np.argmin(dist))
        result.append(WaypointPass(i, x, y, float(dist[k - start]), float(t[k])))
        # The next search starts after segment k (at most one log step, ~1 cm, is skipped).
        start = min(k + 1, len(px) - 1)
    return result


def _rms(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(finite * finite))) if finite.size else math.nan


def _max_abs(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.max(np.abs(finite))) if finite.size else math.nan


def _percentile(values: FloatArray, q: float) -> float:
    finite = values[np.isfinite(values)]
    return float(np.percentile(finite, q)) if finite.size else math.nan


def run_metrics(run: LogTable) -> list[tuple[str, float, str]]:
    """Tracking and timing metrics over the run log's tracking ticks."""
    tracking = np.array([s == "tracking" for s in run.texts["state"]], dtype=bool)
    t = run.col("t")
    pos_err = np.hypot(run.col("ref_x") - run.col("pose_x"), run.col("ref_y") - run.col("pose_y"))
    xtrack = run.col("cross_track_m")[tracking]
    dt = np.diff(t)
    duration = float(t[tracking][-1] - t[tracking][0]) if tracking.sum() >= 2 else math.nan
    return [
        ("tracking time (daemon clock)", duration, "s"),
        ("cross-track error, RMS", _rms(xtrack), "m"),
        ("cross-track error, max", _max_abs(xtrack), "m"),
        ("position error vs reference, RMS", _rms(pos_err[tracking]), "m"),
        ("position error vs reference, max", _max_abs(pos_err[tracking]), "m"),
        ("control ticks while tracking", float(tracking.sum()), ""),
        ("control period (daemon clock), median", _percentile(dt, 50.0) * 1e3, "ms"),
        ("tick compute time (real), median", _percentile(run.col("compute_s"), 50.0) * 1e6, "us"),
        ("tick compute time (real), p99", _percentile(run.col("compute_s"), 99.0) * 1e6, "us"),
        ("tick jitter (daemon clock), p99", _percentile(run.col("jitter_s"), 99.0) * 1e3, "ms"),
    ]


def judge(
    truth: LogTable, run: LogTable | None, waypoints_xy: Sequence[tuple[float, float]]
) -> Verdict:
    """Check the ground truth against the waypoints; gather the table's metrics."""
    if truth.rows == 0:
        raise ValueError(f"{truth.path}: the ground-truth log has no rows")
    passes = waypoint_passes(truth, waypoints_xy)
    lx, ly = waypoints_xy[-1]
    final_distance = math.hypot(float(truth.col("x")[-1]) - lx, float(truth.col("y")[-1]) - ly)
    final_speed = abs(float(truth.col("v")[-1]))
    failures = [
        f"item {p.index} ({p.x:g}, {p.y:g}) missed by {p.miss_m:.2f} m "
        f"(tolerance {WAYPOINT_TOLERANCE_M} m)"
        for p in passes if not p.ok
    ]
    if final_distance > FINAL_TOLERANCE_M:
        failures.append(
            f"stopped {final_distance:.2f} m from the last waypoint "
            f"(tolerance {FINAL_TOLERANCE_M} m)"
        )
    if final_speed > REST_SPEED_MPS:
        failures.append(f"still moving at {final_speed:.2f} m/s when the run ended")
    metrics = [
        ("worst waypoint miss (ground truth)", max(p.miss_m for p in passes), "m"),
        ("final stop from last waypoint", final_distance, "m"),
        ("final speed", final_speed, "m/s"),
        ("simulated time", float(truth.col("t")[-1] - truth.col("t")[0]), "s"),
    ]
    if run is not None and run.rows > 0:
        metrics += run_metrics(run)
    return Verdict(tuple(passes), final_distance, final_speed, tuple(metrics), tuple(failures))


def format_table(verdict: Verdict) -> str:
    """The metrics and the per-waypoint check as aligned text."""
    width = max(len(name) for name, _, _ in verdict.metrics)
    lines = [f"{'metric':<{width}}  {'value':>10}  unit", "-" * (width + 18)]
    for name, value, unit in verdict.metrics:
        shown = "n/a" if not math.isfinite(value) else f"{value:10.3f}".rstrip("0").rstrip(".")
        lines.append(f"{name:<{width}}  {shown:>10}  {unit}")
    lines += ["", f"{'item':<10}{'x [m]':>8}{'y [m]':>8}{'miss [m]':>10}  ok"]
    for p in verdict.passes:
        lines.append(
            f"{p.index:<10}{p.x:>8.2f}{p.y:>8.2f}{p.miss_m:>10.3f}  {'yes' if p.ok else 'NO'}"
        )
    return "\n".join(lines)
