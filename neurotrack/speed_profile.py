"""Path limits and the speed profile they define over arc length.

On a grid of arc-length nodes the speed is capped by cruise speed, lateral
acceleration (v^2 |kappa| <= a_lat) and yaw rate (v |kappa| <= w_max), using the
largest curvature of each cell, and by the paper's start-up ramp
vd(t) = v0 + (vc - v0)(1 - exp(-t/tau)) mapped to arc length. Forward and
backward passes then bound |dv/dt| by max_accel, and the speed is 0 at the last
point and at every stop. A path whose legs have their own cruise speeds caps each
cell by the slower of the legs at its two ends (:func:`cell_cruise`). Within a
cell the acceleration is constant (v^2 linear in s), which makes
the time parameterisation exact and keeps every cap inside the cell. Pieces are
the rows (s0, L, x0, y0, th0, k0, c) of ``neurotrack.path_geometry``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

_STRAIGHT_CELL_M = 0.5
_CURVED_CELL_M = 0.25
_CURVED_CELL_RAD = 0.05

FloatArray = NDArray[np.float64]


def _positive(name: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"PathLimits.{name} must be finite and {bound}, got {value!r}")


@dataclass(frozen=True, slots=True)
class PathLimits:
    """Limits a waypoint path is shaped and timed to respect.

    Attributes:
        cruise_speed_mps: speed on straight legs [m/s].
        max_accel_mps2: bound on |dv/dt| along the path [m/s^2].
        max_lateral_accel_mps2: bound on v^2 |kappa| [m/s^2].
        max_yaw_rate_rad_s: bound on |wd| = v |kappa| [rad/s].
        turn_radius_m: corner fillet radius [m]; None = ``min_turn_radius_m``.
        start_tau_s: time constant of the paper's start-up ramp [s]; 0 = none.
        arrival_tolerance_m: distance to the last point counted as arrived [m].
        swerve_yaw_rate_rad_s: > 0: corners pass through their waypoints, by a swerve
            out before and after the turn driven at this yaw rate at the top leg
            speed (``neurotrack.path_corners``); 0 = corners round the waypoint
            inside, at ~0.44 x the radius for 90 deg [rad/s].
        start_turn_radius_m: radius of the start-up turn onto the first leg when the
            path starts from rest off the leg's direction [m]; None = ``corner_radius_m``.
            A vehicle that turns in place (skid steering) can take a tight one; a car
            needs at least its own turning radius.
        skid_turn_radius_m: the corner radius for a vehicle that turns in place [m];
            None = ``turn_radius_m`` whatever the vehicle. The path uses
            ``turn_radius_m``; :meth:`for_steering` puts this one in its place for a
            skid (a car needs the wider corner, a skid's strays less from the legs).
        pass_through_max_speed_mps: corners pass through their waypoints (with a
            swerve rate > 0) only on a path whose top leg speed is at most this; on a
            faster one they are rounded inside [m/s]. None = at any speed;
            :meth:`for_steering` makes it None for a skid (its tight corners pass
            through at any speed; rounded at 2 m/s, ArduPilot's SITL skid weaved).
    """

    cruise_speed_mps: float = 1.0
    max_accel_mps2: float = 0.5
    max_lateral_accel_mps2: float = 1.0
    max_yaw_rate_rad_s: float = 1.0
    turn_radius_m: float | None = None
    start_tau_s: float = 0.5
    arrival_tolerance_m: float = 0.3
    swerve_yaw_rate_rad_s: float = 0.0
    start_turn_radius_m: float | None = None
    skid_turn_radius_m: float | None = None
    pass_through_max_speed_mps: float | None = None

    def __post_init__(self) -> None:
        _positive("cruise_speed_mps", self.cruise_speed_mps)
        _positive("max_accel_mps2", self.max_accel_mps2)
        _positive("max_lateral_accel_mps2", self.max_lateral_accel_mps2)
        _positive("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s)
        if self.turn_radius_m is not None:
            _positive("turn_radius_m", self.turn_radius_m)
        _positive("start_tau_s", self.start_tau_s, allow_zero=True)
        _positive("arrival_tolerance_m", self.arrival_tolerance_m)
        _positive("swerve_yaw_rate_rad_s", self.swerve_yaw_rate_rad_s, allow_zero=True)
        if self.start_turn_radius_m is not None:
            _positive("start_turn_radius_m", self.start_turn_radius_m)
        if self.skid_turn_radius_m is not None:
            _positive("skid_turn_radius_m", self.skid_turn_radius_m)
        if self.pass_through_max_speed_mps is not None:
            _positive("pass_through_max_speed_mps", self.pass_through_max_speed_mps)

    def for_steering(self, kind: str | None) -> PathLimits:
        """These limits for a vehicle of steering ``kind`` ("car", "skid"; None =
        unknown, planned as a car): a skid's corners get ``skid_turn_radius_m`` and
        pass through their waypoints at any speed."""
        if kind != "skid":
            return self
        radius = self.turn_radius_m if self.skid_turn_radius_m is None else self.skid_turn_radius_m
        return dataclasses.replace(self, turn_radius_m=radius, pass_through_max_speed_mps=None)

    @property
    def min_turn_radius_m(self) -> float:
        """Smallest radius drivable at cruise speed within a_lat and w_max [m]."""
        v = self.cruise_speed_mps
        return max(v * v / self.max_lateral_accel_mps2, v / self.max_yaw_rate_rad_s)

    @property
    def corner_radius_m(self) -> float:
        """The fillet radius corners get when the legs are long enough [m]."""
        return self.min_turn_radius_m if self.turn_radius_m is None else self.turn_radius_m



def _combs(starts: FloatArray, counts: NDArray[np.int64], step: FloatArray) -> FloatArray:
    """``starts[i] + step[i] * j`` for j = 0 .. counts[i], every i, concatenated."""
    rep = np.repeat(np.arange(len(starts)), counts + 1)
    first = np.repeat(np.cumsum(counts + 1) - (counts + 1), counts + 1)
    j = np.arange(rep.size) - first
    combs: FloatArray = starts[rep] + step[rep] * j
    return combs


def _cell_counts(pieces: FloatArray, fine_m: float, fine_until_m: float) -> tuple[
        NDArray[np.int64], NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64]]:
    """Per piece: uniform cells, whether it is a long straight, and a long straight's
    fine cells at its start and its end (see :func:`node_grid`)."""
    s0, length, k0, c = pieces[:, 0], pieces[:, 1], pieces[:, 5], pieces[:, 6]
    turn = np.abs(k0 * length + 0.5 * c * length * length)
    straight = (k0 == 0.0) & (c == 0.0)
    cells = np.where(
        straight,
        np.ceil(length / _STRAIGHT_CELL_M),
        np.ceil(np.maximum(length / _CURVED_CELL_M, turn / _CURVED_CELL_RAD)),
    )
    cells = np.maximum(cells, 2).astype(np.int64)
    head = np.ceil(np.maximum(fine_m, fine_until_m - s0) / _STRAIGHT_CELL_M)
    tail = math.ceil(fine_m / _STRAIGHT_CELL_M) if math.isfinite(fine_m) else 0
    long = straight & ((head + tail + 2) * _STRAIGHT_CELL_M < length)
    head_cells = np.where(long, head, 0).astype(np.int64)
    tail_cells = np.where(long, tail, 0).astype(np.int64)
    return cells, long, head_cells, tail_cells


def grid_size(pieces: FloatArray, ramp_nodes: int, fine_m: float = math.inf,
              fine_until_m: float = 0.0) -> int:
    """How many nodes :func:`node_grid` makes for these arguments (at most; no allocation)."""
    cells, long, head, tail = _cell_counts(pieces, fine_m, fine_until_m)
    uniform = int(np.sum(np.where(long, 0, cells + 1)))
    return uniform + int(np.sum(np.where(long, head + tail + 2, 0))) + ramp_nodes


def node_grid(pieces: FloatArray, ramp_nodes_m: FloatArray, fine_m: float = math.inf,
              fine_until_m: float = 0.0) -> FloatArray:
    """Arc-length nodes [m]: every piece boundary, cells fine on curves, plus ramp nodes.

    A straight longer than its fine ends (``fine_m`` from each end, and from its start
    up to ``fine_until_m`` of the whole path) has fine cells there and one cell in
    between: the speed changes only near the ends (where the path accelerates
    from or brakes for a corner, the ramp or the stop), so the middle is at cruise
    speed and one cell is exact. This makes a straight's cost independent of its
    length; ``fine_m = inf`` gives fine cells everywhere.
    """
    s0, length = pieces[:, 0], pieces[:, 1]
    cells, long, head, tail = _cell_counts(pieces, fine_m, fine_until_m)
    short = ~long
    step = np.full(len(pieces), _STRAIGHT_CELL_M)
    chunks = [
        _combs(s0[short], cells[short], length[short] / cells[short]),
        _combs(s0[long], head[long], step[long]),
        _combs(s0[long] + length[long], tail[long], -step[long]),
    ]
    total = float(pieces[-1, 0] + pieces[-1, 1])
    chunks.append(ramp_nodes_m[ramp_nodes_m < total])
    # Sorted, then near-duplicates dropped (exact duplicates included). Not
    # np.unique: its first call imports numpy.ma (~25 ms), inside a control tick.
    nodes = np.sort(np.concatenate(chunks))
    keep = np.concatenate([[True], np.diff(nodes) > 1e-9])
    grid: FloatArray = nodes[keep]
    grid[-1] = total
    return grid


def ramp_ceiling(s_nodes: FloatArray, limits: PathLimits, start_speed_mps: float) -> FloatArray:
    """The start-up ramp v(t) = v0 + (vc - v0)(1 - exp(-t/tau)) as a cap over arc length."""
    cruise, tau = limits.cruise_speed_mps, limits.start_tau_s
    if tau == 0.0 or start_speed_mps >= cruise:
        return np.full(len(s_nodes), np.inf)
    t = np.linspace(0.0, 10.0 * tau, 4001)
    decay = np.exp(-t / tau)
    v = cruise - (cruise - start_speed_mps) * decay
    s = cruise * t - (cruise - start_speed_mps) * tau * (1.0 - decay)
    ceiling: FloatArray = np.interp(s_nodes, s, v, right=np.inf)
    return ceiling


def speed_profile(
    s_nodes: FloatArray, cell_kappa: FloatArray, limits: PathLimits, start_speed_mps: float,
    cell_cruise: FloatArray | None = None, stop_s: Sequence[float] = (),
) -> FloatArray:
    """Node speeds [m/s] within every cap, |dv/dt| <= max_accel, 0 at the end.

    Args:
        cell_cruise: the cruise cap of each cell [m/s]; None: ``limits.cruise_speed_mps``
            everywhere (which then only shapes the start-up ramp).
        stop_s: arc lengths [m] where the path comes to rest (each must be a node).
    """
    accel = limits.max_accel_mps2
    with np.errstate(divide="ignore"):
        cap = np.minimum(
            np.sqrt(limits.max_lateral_accel_mps2 / cell_kappa),
            limits.max_yaw_rate_rad_s / cell_kappa,
        )
    cell_cap = np.minimum(cap, limits.cruise_speed_mps if cell_cruise is None else cell_cruise)
    ceiling = np.minimum(np.concatenate([[np.inf], cell_cap]), np.concatenate([cell_cap, [np.inf]]))
    ceiling = np.minimum(ceiling, ramp_ceiling(s_nodes, limits, start_speed_mps))
    # A takeover faster than the caps brakes from its start speed at max_accel: the
    # deceleration limit wins over the curvature caps until it has slowed (the
    # alternative is a speed step at t = 0).
    braking = np.sqrt(np.maximum(0.0, start_speed_mps**2 - 2.0 * accel * s_nodes))
    ceiling = np.maximum(ceiling, braking)
    for s in stop_s:
        k = int(np.argmin(np.abs(s_nodes - s)))
        if abs(float(s_nodes[k]) - s) > 1e-6:
            raise ValueError(f"a stop at s = {s} m is not a node of the grid")  # a bug
        ceiling[k] = 0.0
    ceiling[0], ceiling[-1] = start_speed_mps, 0.0
    ds2a = (2.0 * accel * np.diff(s_nodes)).tolist()
    v2 = (ceiling * ceiling).tolist()
    for k in range(len(v2) - 1):
        v2[k + 1] = min(v2[k + 1], v2[k] + ds2a[k])
    for k in range(len(v2) - 2, -1, -1):
        v2[k] = min(v2[k], v2[k + 1] + ds2a[k])
    speeds: FloatArray = np.sqrt(np.array(v2))
    return speeds


def cell_cruise(s_nodes: FloatArray, waypoint_s: Sequence[float],
                leg_speeds_mps: Sequence[float]) -> FloatArray:
    """The cruise cap of each cell [m/s]: the slower of the legs its two ends lie on.

    Leg i runs from ``waypoint_s[i - 1]`` to ``waypoint_s[i]`` at ``leg_speeds_mps[i]``
    (the entry for the first point is unused); beyond the last point the last leg's.
    """
    ws = np.asarray(waypoint_s, dtype=np.float64)
    speeds = np.asarray(leg_speeds_mps, dtype=np.float64)
    leg = np.clip(np.searchsorted(ws, s_nodes, side="left"), 1, len(ws) - 1)
    at_node = speeds[leg]
    cruise: FloatArray = np.minimum(at_node[:-1], at_node[1:])
    return cruise


class PathBudgetError(ValueError):
    """A path would need more arc-length nodes than its budget allows.

    Attributes:
        nodes: how many the path needs.
        budget: the most allowed.
        length_m: the path's length [m].
    """

    def __init__(self, nodes: int, budget: int, length_m: float) -> None:
        super().__init__(
            f"the path needs {nodes} samples for {length_m / 1000.0:.1f} km, over the "
            f"limit of {budget} (fewer corners or shorter curves)")
        self.nodes = nodes
        self.budget = budget
        self.length_m = length_m

    def __reduce__(self) -> tuple[type[PathBudgetError], tuple[int, int, float]]:
        """Pickled by its fields (a worker process hands it back to the daemon)."""
        return type(self), (self.nodes, self.budget, self.length_m)


def fine_zones(limits: PathLimits, start_speed_mps: float,
               top_speed_mps: float | None = None) -> tuple[float, float]:
    """(fine_m, fine_until_m) for :func:`node_grid`: how far from a straight's ends the
    speed can still change (accelerating to or braking from the fastest of cruise, the
    fastest leg ``top_speed_mps`` and start speed), and how far the start-up ramp and a
    takeover's braking reach [m]."""
    a = limits.max_accel_mps2
    v = max(limits.cruise_speed_mps, start_speed_mps, top_speed_mps or 0.0)
    margin = 2.0 * _STRAIGHT_CELL_M
    fine_m = v * v / (2.0 * a) + margin
    ramp_m = 10.0 * limits.start_tau_s * limits.cruise_speed_mps  # ramp_ceiling's reach
    return fine_m, ramp_m + start_speed_mps**2 / (2.0 * a) + margin


def _ramp_nodes(limits: PathLimits, start_speed_mps: float) -> FloatArray:
    """Nodes where the ramp is at t = k tau / 50 (none without a ramp)."""
    cruise, tau = limits.cruise_speed_mps, limits.start_tau_s
    if tau == 0.0 or start_speed_mps >= cruise:
        return np.zeros(0)
    t = np.linspace(0.0, 8.0 * tau, 401)
    ramp_s: FloatArray = cruise * t - (cruise - start_speed_mps) * tau * (1.0 - np.exp(-t / tau))
    return ramp_s


def count_nodes(pieces: FloatArray, limits: PathLimits, start_speed_mps: float,
                top_speed_mps: float | None = None) -> int:
    """How many nodes :func:`grid_for` makes (at most), without making them."""
    ramp = _ramp_nodes(limits, start_speed_mps)
    return grid_size(pieces, len(ramp), *fine_zones(limits, start_speed_mps, top_speed_mps))


def grid_for(pieces: FloatArray, limits: PathLimits, start_speed_mps: float,
             max_nodes: int | None = None, top_speed_mps: float | None = None) -> FloatArray:
    """Node grid with the ramp resolved: nodes where the ramp is at t = k tau / 50.

    ``top_speed_mps``: the fastest leg, if legs have their own speeds.

    Raises:
        PathBudgetError: if it would hold more than ``max_nodes`` nodes (checked
            before any node is made).
    """
    ramp = _ramp_nodes(limits, start_speed_mps)
    fine_m, fine_until_m = fine_zones(limits, start_speed_mps, top_speed_mps)
    if max_nodes is not None:
        nodes = grid_size(pieces, len(ramp), fine_m, fine_until_m)
        if nodes > max_nodes:
            raise PathBudgetError(nodes, max_nodes, float(pieces[-1, 0] + pieces[-1, 1]))
    return node_grid(pieces, ramp, fine_m, fine_until_m)


def cell_kappa(pieces: FloatArray, s_nodes: FloatArray) -> FloatArray:
    """Largest |curvature| [1/m] over each cell (curvature is linear within a piece)."""
    mid = 0.5 * (s_nodes[:-1] + s_nodes[1:])
    idx = np.clip(np.searchsorted(pieces[:, 0], mid, side="right") - 1, 0, len(pieces) - 1)
    s0, k0, c = pieces[idx, 0], pieces[idx, 5], pieces[idx, 6]
    at_lo = np.abs(k0 + c * (s_nodes[:-1] - s0))
    at_hi = np.abs(k0 + c * (s_nodes[1:] - s0))
    kappa: FloatArray = np.maximum(at_lo, at_hi)
    return kappa
