"""Waypoint paths: a list of (x, y) points [m] becomes a smooth, timed reference.

Geometry. Consecutive waypoints are joined by straight legs; every corner is
rounded by a symmetric clothoid-arc-clothoid fillet (half of the heading change
in the two clothoids, half in the arc), so heading *and curvature* are
continuous and wd = vd * kappa has no steps. The fillet radius is the turn
radius (by default the smallest one the limits allow at cruise speed); where two
corners compete for a short leg, both fillets shrink in proportion, never
overlapping and never leaving a kink. A tighter fillet is simply driven slower.

Speed. On a grid of arc-length nodes the speed is capped by cruise speed,
lateral acceleration (v^2 |kappa| <= a_lat) and yaw rate (v |kappa| <= w_max),
using the largest curvature of each cell, and by the paper's start-up ramp
vd(t) = v0 + (vc - v0)(1 - exp(-t/tau)) mapped to arc length. Forward and
backward passes then bound |dv/dt| by max_accel, and the speed is 0 at the last
point. Within a cell the acceleration is constant (v^2 linear in s), which makes
the time parameterisation exact and keeps every cap inside the cell.

Queries. ``sample(t)`` and ``sample_at_s(s)`` bisect sorted node tables:
O(log n) in the number of waypoints. ``project`` searches a window of arc
length around a hint (so it cannot jump to another leg of a crossing path) or,
without a hint, the whole path through a grid of 2 m cells (about constant time
near the path; a point more than ~20 m from it falls back to checking every
chord). ``cross_track_m`` is the unhinted distance.

Takeover. ``start_speed_mps`` and ``start_heading_rad`` make the path leave the
first point at the rover's current speed and heading: virtual corners ahead of
the start (one, or two for a start heading more than 100 deg off the first leg)
turn it onto the first leg, sized for the start speed where the leg allows. If
that turn is still too tight for the start speed, the path keeps the
deceleration limit (no speed step at t = 0) and exceeds the curvature caps until
it has slowed.

Stops and leg speeds. ``options`` (one :class:`WaypointOptions` per point) asks
for more than a position: a point with ``hold_s > 0`` is a stop, where the path
passes exactly through the point (no fillet) and comes to rest; it leaves along
the heading it arrived with and turns onto the next leg by the same virtual
corners a takeover start uses (so a stop may also reverse the path, which a
fillet cannot). ``speed_mps`` is the cruise speed of the leg *to* that point
(from the previous point's closest path point to this one's), in place of
``limits.cruise_speed_mps``; every other cap and the acceleration limit still
apply, so the speed changes smoothly, before the corner for a slower leg and
after it for a faster one. How long to wait at a stop and when a point counts
as reached (``accept_radius_m``) are the governor's (``neurotrack.governor``);
the path carries them as :attr:`WaypointPath.waypoint_hold_s` and
:attr:`WaypointPath.waypoint_accept_m`. Without ``options`` the path is exactly
what it was before they existed.

Input rules. Points must be finite; consecutive points closer than
``MERGE_DISTANCE_M`` are merged (not rejected), and fewer than two distinct
points is an error. A corner that turns by more than ``MAX_DEFLECTION_RAD``
(an out-and-back reversal) is rejected: no fillet can join the two legs
smoothly, so add a waypoint to one side.

Modules. The pieces and corner fitting are ``neurotrack.path_geometry``, the
limits and speed profile ``neurotrack.speed_profile``, the nearest-chord index
``neurotrack.path_query``; this module joins them into the timed path.
"""

from __future__ import annotations

import dataclasses
import math
from bisect import bisect_left, bisect_right
from collections.abc import Generator, Sequence
from dataclasses import dataclass

import numpy as np

from neurotrack.geometry import DesiredState, Pose, wrap_angle
from neurotrack.path_corners import pass_through_corners
from neurotrack.path_geometry import (
    CLOTHOID_SHARE,
    MAX_DEFLECTION_RAD,
    MERGE_DISTANCE_M,
    REST_ENTRY_SHARE,
    FloatArray,
    Points,
    clean_points,
    clothoid_xy,
    fit_corners,
    lay_pieces,
    piece_point,
    start_vertices,
)
from neurotrack.path_query import ChordArrays, ChordIndex
from neurotrack.path_transfer import PathTables
from neurotrack.speed_profile import (
    PathBudgetError,
    PathLimits,
    cell_cruise,
    cell_kappa,
    count_nodes,
    grid_for,
    speed_profile,
)

__all__ = [
    "MAX_DEFLECTION_RAD", "MAX_PATH_NODES", "MERGE_DISTANCE_M", "PathBudgetError", "PathLimits",
    "Points", "WaypointOptions", "WaypointPath", "path_nodes",
]

#: The most arc-length nodes one path may have. A node costs about 0.45 kB and
#: 4 us to build (``benchmarks/bench_path_budget.py``), so this bounds a build to
#: roughly 90 MB and 1 s on the rover's computer; a long straight costs a few
#: nodes at its ends whatever its length, a corner tens to hundreds (fine on
#: curves), so the budget is met by all but missions of thousands of wide curves.
MAX_PATH_NODES = 150_000


@dataclass(frozen=True, slots=True)
class WaypointOptions:
    """What a mission asks of one waypoint beyond its position.

    Attributes:
        hold_s: stop at the point and wait this long before going on [s] (0: pass
            through; MAV_CMD_NAV_WAYPOINT param1).
        accept_radius_m: the point counts as reached within this distance [m];
            None: ``PathLimits.arrival_tolerance_m`` (NAV_WAYPOINT param2).
        speed_mps: cruise speed of the leg to this point [m/s]; None:
            ``PathLimits.cruise_speed_mps`` (MAV_CMD_DO_CHANGE_SPEED before it).
    """

    hold_s: float = 0.0
    accept_radius_m: float | None = None
    speed_mps: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError(f"hold_s must be finite and >= 0 s, got {self.hold_s!r}")
        for name in ("accept_radius_m", "speed_mps"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")


_PLAIN = WaypointOptions()


def _options_for(points: int, options: Sequence[WaypointOptions] | None
                 ) -> tuple[WaypointOptions, ...]:
    if options is None:
        return (_PLAIN,) * points
    if len(options) != points:
        raise ValueError(f"options must give one entry per point: {len(options)} for "
                         f"{points} points")
    return tuple(options)


@dataclass(frozen=True, slots=True)
class _Shape:
    """A path's vertices after the virtual turns are added, and their names."""

    vertices: FloatArray
    position: list[int]  # index in ``vertices`` of each cleaned vertex
    names: list[str]
    stops: list[int]  # indices in ``vertices`` where the path comes to rest
    start_turn: int = 0  # virtual vertices of the start-up turn (after the first)
    rest_turns: tuple[int, ...] = ()  # indices of the corners that leave a point of rest

    def entry_share(self) -> FloatArray:
        """Every vertex's entry clothoid share (``fit_corners``): short where a turn
        leaves a point of rest."""
        share = np.full(len(self.vertices), CLOTHOID_SHARE)
        share[list(self.rest_turns)] = REST_ENTRY_SHARE
        return share


def _shape(vertices: FloatArray, index_map: list[int], options: tuple[WaypointOptions, ...],
           radius_m: float, start: tuple[float, float] | None,
           labels: Sequence[str] | None = None) -> _Shape:
    """Add the virtual corners of a start heading (``start`` = (heading, radius)) and
    of every stop (a stop leaves along its arrival heading, see the module docstring).

    ``labels`` name the input points in errors (default "waypoint <index>")."""
    if labels is not None and len(labels) != len(index_map):
        raise ValueError(f"labels must name every point: {len(labels)} for "
                         f"{len(index_map)} points")
    first = {v: i for i, v in reversed(list(enumerate(index_map)))}
    name = {v: f"waypoint {i}" if labels is None else labels[i] for v, i in first.items()}
    last = len(vertices) - 1
    stop_vertices = {index_map[i] for i, o in enumerate(options) if i > 0 and o.hold_s > 0.0}
    rows: list[FloatArray] = [vertices[0]]
    position, names, stops = [0], ["the start"], []
    rest_turns: list[int] = []

    def turn(v: int, heading_rad: float, turn_radius_m: float, label: str,
             rejoin: bool = False) -> None:
        pair = np.vstack([rows[-1], vertices[v + 1]])
        extra, count, from_rest = start_vertices(pair, heading_rad, turn_radius_m, rejoin)
        if from_rest:
            rest_turns.append(len(rows))
        rows.extend(extra[1 : 1 + count])
        names.extend(f"{label} {k}" for k in range(count))

    if start is not None:
        turn(0, start[0], start[1], "a start-up turn", rejoin=True)
    start_turn = len(rows) - 1
    for v in range(1, last + 1):
        before = rows[-1]
        rows.append(vertices[v])
        position.append(len(rows) - 1)
        # A first waypoint close behind the rover can be unreachable from the start-up
        # turn (a U-turn into a sharp second leg): its errors say where it comes from.
        names.append(f"{name[v]} (reached from the start-up turn)" if v == 1 and start_turn
                     else name[v])
        if v in stop_vertices and v < last:
            stops.append(len(rows) - 1)
            arrival = math.atan2(vertices[v][1] - before[1], vertices[v][0] - before[0])
            turn(v, arrival, radius_m, f"the turn after {name[v]},")
    stops.append(len(rows) - 1)
    return _Shape(np.array(rows), position, names, stops, start_turn, tuple(rest_turns))


def _pass_through(shape: _Shape, limits: PathLimits, top_speed_mps: float
                  ) -> tuple[_Shape, float | FloatArray]:
    """Pass-through corners (``neurotrack.path_corners``) at the waypoints, if the limits
    ask for them; returns the shape and the fillet radius (one, or one per vertex)."""
    radius = limits.corner_radius_m
    rate = limits.swerve_yaw_rate_rad_s
    fastest = limits.pass_through_max_speed_mps
    if rate == 0.0 or (fastest is not None and top_speed_mps > fastest):
        return shape, radius
    stops = set(shape.stops)
    candidates = [p for p in shape.position if p not in stops]
    vertices, names, index, radii = pass_through_corners(
        shape.vertices, shape.names, candidates, radius, top_speed_mps / rate)
    return _Shape(vertices, [index[p] for p in shape.position], names,
                  [index[p] for p in shape.stops], index[shape.start_turn],
                  tuple(index[p] for p in shape.rest_turns)), radii


def _leg_speeds(options: tuple[WaypointOptions, ...], limits: PathLimits) -> tuple[float, ...]:
    """Cruise speed of the leg to each point [m/s] (the first entry is unused)."""
    cruise = limits.cruise_speed_mps
    return tuple(cruise if o.speed_mps is None else o.speed_mps for o in options)


def path_nodes(points_xy: Points, limits: PathLimits,
               options: Sequence[WaypointOptions] | None = None,
               labels: Sequence[str] | None = None) -> int:
    """How many nodes the path from rest through ``points_xy`` needs (its build cost).

    Shapes the path (pieces only, about 10 us a waypoint), makes no nodes: a cheap
    check that a mission can be built within :data:`MAX_PATH_NODES`.

    Raises:
        ValueError: naming the bad point or corner (as :meth:`WaypointPath.build`).
    """
    vertices, index_map = clean_points(points_xy)
    opts = _options_for(len(index_map), options)
    shape = _shape(vertices, index_map, opts, limits.corner_radius_m, None, labels)
    speeds = _leg_speeds(opts, limits)
    shape, radii = _pass_through(shape, limits, max(speeds[1:]))
    share = shape.entry_share()
    deflection, fillet, tangent = fit_corners(shape.vertices, radii, shape.names, share)
    pieces, _ = lay_pieces(shape.vertices, deflection, fillet, tangent, share)
    ramp = limits if speeds[1] == limits.cruise_speed_mps else dataclasses.replace(
        limits, cruise_speed_mps=speeds[1])
    return count_nodes(pieces, ramp, 0.0, max(speeds[1:]))


class WaypointPath:
    """A smooth, timed reference through waypoints (implements ``Reference``).

    Build with :meth:`build`. Arc length s [m] runs from 0 at the first point to
    ``length_m`` at the last; time t [s] from 0 to ``duration_s``.
    """

    __slots__ = (
        "_a_list",
        "_index",
        "_piece_rows",
        "_piece_s0",
        "_pieces",
        "_s_list",
        "_s_nodes",
        "_t_list",
        "_v_list",
        "_waypoint_accept_m",
        "_waypoint_hold_s",
        "_waypoint_s",
        "_x_nodes",
        "_y_nodes",
        "limits",
    )

    def __init__(
        self, pieces: FloatArray, s_nodes: FloatArray, v_nodes: FloatArray,
        waypoint_s: tuple[float, ...], limits: PathLimits,
    ) -> None:
        """Use :meth:`build`; this takes already-validated tables."""
        ds = np.diff(s_nodes)
        v2 = v_nodes * v_nodes
        accel = np.diff(v2) / (2.0 * ds)
        dt = 2.0 * ds / (v_nodes[:-1] + v_nodes[1:])
        xs, ys = _positions(pieces, s_nodes)
        tables = PathTables(
            limits, pieces, s_nodes, v_nodes, accel, np.concatenate([[0.0], np.cumsum(dt)]),
            xs, ys, ChordArrays.of(xs, ys), waypoint_s, (0.0,) * len(waypoint_s),
            (limits.arrival_tolerance_m,) * len(waypoint_s))
        for _ in self._fill(tables):
            pass

    @classmethod
    def assemble(cls, tables: PathTables) -> Generator[None, None, WaypointPath]:
        """The path of :meth:`tables`, made in steps: one ``next`` per chunk of a few
        thousand rows (each well under a millisecond), the path as the generator's
        return value (``neurotrack.path_transfer`` says why)."""
        path = cls.__new__(cls)
        yield from path._fill(tables)
        return path

    def tables(self) -> PathTables:
        """This path as arrays only (what :meth:`assemble` takes): cheap to pickle."""
        return PathTables(
            self.limits, self._pieces, self._s_nodes, np.array(self._v_list),
            np.array(self._a_list), np.array(self._t_list), self._x_nodes, self._y_nodes,
            self._index.arrays(), self._waypoint_s, self._waypoint_hold_s,
            self._waypoint_accept_m)

    def _fill(self, tables: PathTables) -> Generator[None, None, None]:
        self.limits = tables.limits
        self._pieces = pieces = tables.pieces
        self._s_nodes = tables.s_nodes
        # Plain float rows for the per-tick queries (numpy indexing costs ~1 us a call
        # and much more with cold caches; see docs/BENCHMARKS.md "Daemon").
        self._piece_s0: list[float] = []
        yield from _extend(self._piece_s0, pieces[:, 0])
        self._piece_rows: list[tuple[float, ...]] = []
        for lo in range(0, len(pieces), _CHUNK):
            self._piece_rows.extend(tuple(r) for r in pieces[lo : lo + _CHUNK].tolist())
            yield
        self._s_list: list[float] = []
        yield from _extend(self._s_list, tables.s_nodes)
        self._v_list: list[float] = []
        yield from _extend(self._v_list, tables.v_nodes)
        self._a_list: list[float] = []
        yield from _extend(self._a_list, tables.accel)
        self._t_list: list[float] = []
        yield from _extend(self._t_list, tables.t_nodes)
        self._x_nodes, self._y_nodes = tables.x_nodes, tables.y_nodes
        self._index = yield from ChordIndex.assemble(tables.index)
        self._waypoint_s = tables.waypoint_s
        self._waypoint_hold_s = tables.waypoint_hold_s
        self._waypoint_accept_m = tables.waypoint_accept_m

    @classmethod
    def build(
        cls,
        points_xy: Points,
        limits: PathLimits,
        start_speed_mps: float = 0.0,
        start_heading_rad: float | None = None,
        max_nodes: int = MAX_PATH_NODES,
        options: Sequence[WaypointOptions] | None = None,
        labels: Sequence[str] | None = None,
    ) -> WaypointPath:
        """Shape and time a path through ``points_xy`` ([[x, y], ...] [m], ENU).

        Args:
            points_xy: waypoints; the first is where the path starts (usually the
                rover's position). Near-duplicates (< ``MERGE_DISTANCE_M``) merge.
            limits: speed, acceleration and turn limits.
            start_speed_mps: path speed at t = 0 [m/s] (a takeover while moving).
            start_heading_rad: path heading at t = 0 [rad]; None = along the first leg.
            max_nodes: the node budget (checked before the nodes are made).
            options: one per point: stops, acceptance radii, leg speeds (see the
                module docstring); None = none of them.
            labels: one per point, naming it in errors ("item 3"); None =
                "waypoint <index>".

        Raises:
            PathBudgetError: (a ValueError) the path needs more than ``max_nodes``.
            ValueError: naming the bad point, corner or argument.
        """
        if not (math.isfinite(start_speed_mps) and start_speed_mps >= 0.0):
            raise ValueError(f"start_speed_mps must be finite and >= 0, got {start_speed_mps!r}")
        if start_heading_rad is not None and not math.isfinite(start_heading_rad):
            raise ValueError(f"start_heading_rad must be finite, got {start_heading_rad!r}")
        vertices, index_map = clean_points(points_xy)
        opts = _options_for(len(index_map), options)
        radius = limits.corner_radius_m
        start = None
        if start_heading_rad is not None:
            # The start-up turn is sized for the start speed where the first leg allows.
            v0 = start_speed_mps
            start_radius = max(
                radius if limits.start_turn_radius_m is None else limits.start_turn_radius_m,
                v0 * v0 / limits.max_lateral_accel_mps2, v0 / limits.max_yaw_rate_rad_s
            )
            start = (start_heading_rad, start_radius)
        shape = _shape(vertices, index_map, opts, radius, start, labels)
        speeds = _leg_speeds(opts, limits)
        shape, radii = _pass_through(shape, limits, max(speeds[1:]))
        if start is not None and shape.start_turn:  # the start-up turn has its own radius
            radii = np.broadcast_to(radii, (len(shape.vertices),)).copy()
            radii[1 : 1 + shape.start_turn] = start[1]
        share = shape.entry_share()
        deflection, fillet, tangent = fit_corners(shape.vertices, radii, shape.names, share)
        pieces, vertex_s = lay_pieces(shape.vertices, deflection, fillet, tangent, share)
        # The start-up ramp rises to the first leg's speed.
        ramp = limits if speeds[1] == limits.cruise_speed_mps else dataclasses.replace(
            limits, cruise_speed_mps=speeds[1])
        s_nodes = grid_for(pieces, ramp, start_speed_mps, max_nodes, max(speeds[1:]))
        kappa = cell_kappa(pieces, s_nodes)
        waypoint_s = tuple(float(vertex_s[shape.position[v]]) for v in index_map)
        cruise = None if options is None else cell_cruise(s_nodes, waypoint_s, speeds)
        stop_s = [float(vertex_s[v]) for v in shape.stops]
        v_nodes = speed_profile(s_nodes, kappa, ramp, start_speed_mps, cruise, stop_s)
        path = cls(pieces, s_nodes, v_nodes, waypoint_s, limits)
        path._waypoint_hold_s = tuple(0.0 if i == 0 else o.hold_s for i, o in enumerate(opts))
        path._waypoint_accept_m = tuple(
            limits.arrival_tolerance_m if o.accept_radius_m is None else o.accept_radius_m
            for o in opts)
        return path

    # ------------------------------------------------------------ queries --

    @property
    def length_m(self) -> float:
        """Arc length of the whole path [m]."""
        return self._s_list[-1]

    @property
    def duration_s(self) -> float:
        """Time from the start to the stop at the last point [s]."""
        return self._t_list[-1]

    @property
    def waypoint_s(self) -> tuple[float, ...]:
        """Arc length [m] where each input waypoint is passed (or closest)."""
        return self._waypoint_s

    @property
    def waypoint_hold_s(self) -> tuple[float, ...]:
        """How long the path waits at each input waypoint [s] (0: it passes through)."""
        return self._waypoint_hold_s

    @property
    def waypoint_accept_m(self) -> tuple[float, ...]:
        """Within what distance [m] each input waypoint counts as reached."""
        return self._waypoint_accept_m

    @property
    def end_pose(self) -> Pose:
        """Pose at the last point."""
        x, y, th, _ = self._geometry(self.length_m)
        return Pose(x, y, th)

    def timing(self, t: float) -> tuple[float, float, float]:
        """Arc length [m], speed [m/s] and acceleration [m/s^2] at time ``t`` [s]."""
        if not math.isfinite(t):
            raise ValueError(f"sample time must be finite, got {t!r}")
        times = self._t_list
        if t >= times[-1]:
            return self._s_list[-1], 0.0, 0.0
        k = max(0, bisect_right(times, t) - 1)
        tau = t - times[k]
        v0, a = self._v_list[k], self._a_list[k]
        s = min(self._s_list[k] + v0 * tau + 0.5 * a * tau * tau, self._s_list[k + 1])
        return s, max(0.0, v0 + a * tau), a

    def time_at_s(self, s: float) -> float:
        """The time [s] at which the path reaches arc length ``s`` [m] (clamped)."""
        s = min(max(s, 0.0), self.length_m)
        k = min(max(0, bisect_right(self._s_list, s) - 1), len(self._a_list) - 1)
        v0, a, ds = self._v_list[k], self._a_list[k], s - self._s_list[k]
        v = math.sqrt(max(0.0, v0 * v0 + 2.0 * a * ds))
        tau = (v - v0) / a if abs(a) > 1e-12 else ds / max(v0, 1e-12)
        return self._t_list[k] + tau

    def speed_at_s(self, s: float) -> float:
        """Profile speed [m/s] at arc length ``s`` [m] (0 outside the path)."""
        if s <= 0.0 or s >= self.length_m:
            return self._v_list[0] if s <= 0.0 else 0.0
        k = min(bisect_right(self._s_list, s) - 1, len(self._a_list) - 1)
        v0 = self._v_list[k]
        return math.sqrt(max(0.0, v0 * v0 + 2.0 * self._a_list[k] * (s - self._s_list[k])))

    def sample(self, t: float) -> DesiredState:
        """Desired state at time ``t`` [s] since the start (held at the end)."""
        s, v, _ = self.timing(max(t, 0.0))
        x, y, th, kappa = self._geometry(s)
        return DesiredState(x, y, th, v, v * kappa)

    def sample_at_s(self, s: float) -> DesiredState:
        """Desired state at arc length ``s`` [m], with the profile speed there."""
        if not math.isfinite(s):
            raise ValueError(f"arc length must be finite, got {s!r}")
        s = min(max(s, 0.0), self.length_m)
        v = self.speed_at_s(s)
        x, y, th, kappa = self._geometry(s)
        return DesiredState(x, y, th, v, v * kappa)

    def geometry_at_s(self, s: float) -> tuple[float, float, float, float]:
        """x [m], y [m], heading [rad] and signed curvature [1/m] at arc length ``s``
        (clamped): what ``sample_at_s`` and ``curvature_at_s`` give, in one evaluation."""
        if not math.isfinite(s):
            raise ValueError(f"arc length must be finite, got {s!r}")
        return self._geometry(min(max(s, 0.0), self.length_m))

    def curvature_at_s(self, s: float) -> float:
        """Signed curvature [1/m] at arc length ``s`` (positive = turning left)."""
        return self._geometry(min(max(s, 0.0), self.length_m))[3]

    def project(
        self, x: float, y: float, s_hint: float | None = None, window_m: float = 5.0
    ) -> float:
        """Arc length [m] of the path point closest to (x, y) [m].

        With ``s_hint`` only arc lengths within ``window_m`` of it are searched:
        O(log n + window), and a crossing leg further along cannot capture it.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"cannot project a non-finite point ({x!r}, {y!r})")
        if s_hint is not None and math.isfinite(s_hint):
            lo = max(0, bisect_right(self._s_list, s_hint - window_m) - 1)
            hi = min(len(self._s_list) - 1, bisect_right(self._s_list, s_hint + window_m))
            k_hint = bisect_right(self._s_list, s_hint) - 1
            k, u = self._index.nearest_in(x, y, lo, hi, min(max(k_hint, lo), hi - 1))
        else:
            k, u = self._index.nearest_anywhere(x, y)
        s_lo, s_hi = self._s_list[k], self._s_list[k + 1]
        return self._refine(x, y, s_lo + u * (s_hi - s_lo), s_lo, s_hi)

    def project_within(self, x: float, y: float, s_lo: float, s_hi: float,
                       s_hint: float | None = None) -> float:
        """Arc length [m] of the point closest to (x, y) [m] among arc lengths [s_lo, s_hi].

        The window is clamped to the path; the answer never leaves it (a point nearest
        to a part of the path beyond ``s_hi`` gets ``s_hi``). ``s_hint`` (a guess in
        the window, e.g. the last answer) only makes it faster. O(log n + window).
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"cannot project a non-finite point ({x!r}, {y!r})")
        if not (math.isfinite(s_lo) and math.isfinite(s_hi)):
            raise ValueError(f"the window must be finite, got [{s_lo!r}, {s_hi!r}]")
        s_lo = min(max(s_lo, 0.0), self.length_m)
        s_hi = min(max(s_hi, s_lo), self.length_m)
        last = len(self._s_list) - 1
        lo = min(max(0, bisect_right(self._s_list, s_lo) - 1), last - 1)
        hi = min(last, max(lo + 1, bisect_left(self._s_list, s_hi)))
        first = lo if s_hint is None else bisect_right(self._s_list, s_hint) - 1
        k, u = self._index.nearest_in(x, y, lo, hi, min(max(first, lo), hi - 1))
        s_k, s_k1 = self._s_list[k], self._s_list[k + 1]
        s = self._refine(x, y, s_k + u * (s_k1 - s_k), s_k, s_k1)
        return min(max(s, s_lo), s_hi)

    def cross_track_m(self, x: float, y: float) -> float:
        """Distance [m] from (x, y) to the closest point of the path (>= 0)."""
        px, py, _, _ = self._geometry(self.project(x, y))
        return math.hypot(x - px, y - py)

    # ----------------------------------------------------------- internals --

    def _refine(self, x: float, y: float, s: float, s_lo: float, s_hi: float) -> float:
        """Two safeguarded Newton steps on (P(s) - q) . T(s) = 0 within one cell."""
        for _ in range(2):
            px, py, th, kappa = self._geometry(s)
            dx, dy = px - x, py - y
            c, sn = math.cos(th), math.sin(th)
            slope = 1.0 + kappa * (-sn * dx + c * dy)
            if slope < 0.1:
                break
            s = min(max(s - (dx * c + dy * sn) / slope, s_lo), s_hi)
        return s

    def _geometry(self, s: float) -> tuple[float, float, float, float]:
        """x [m], y [m], heading [rad] and curvature [1/m] at arc length s."""
        i = max(0, bisect_right(self._piece_s0, s) - 1)
        s0, _, x0, y0, th0, k0, c = self._piece_rows[i]
        u = s - s0
        x, y = piece_point(x0, y0, th0, k0, c, u)
        return x, y, wrap_angle(th0 + k0 * u + 0.5 * c * u * u), k0 + c * u


_CHUNK = 4096  # rows converted to plain floats per step (each well under a millisecond)


def _extend(values: list[float], array: FloatArray) -> Generator[None, None, None]:
    """Append ``array`` to ``values`` as plain floats, one chunk per step."""
    for lo in range(0, len(array), _CHUNK):
        values.extend(array[lo : lo + _CHUNK].tolist())
        yield


def _positions(p: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Positions at sorted arc lengths ``s`` on the pieces ``p`` (vectorised over all nodes)."""
    idx = np.clip(np.searchsorted(p[:, 0], s, side="right") - 1, 0, len(p) - 1)
    u = s - p[idx, 0]
    x0, y0, th0, k0, c = (p[idx, j] for j in range(2, 7))
    half = 0.5 * k0 * u
    chord = u * np.sinc(half / math.pi)  # 2 sin(k0 u / 2) / k0, exact for k0 -> 0
    xs = x0 + chord * np.cos(th0 + half)
    ys = y0 + chord * np.sin(th0 + half)
    cl = np.flatnonzero(c != 0.0)
    if cl.size:
        cx, cy = clothoid_xy(x0[cl], y0[cl], th0[cl], k0[cl], c[cl], u[cl])
        xs[cl], ys[cl] = cx, cy
    return xs, ys
