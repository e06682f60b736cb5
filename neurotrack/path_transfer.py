"""A built path as arrays only: what crosses a process boundary, and cheaply.

The daemon builds waypoint paths in a worker process (``neurotrack.service.worker``),
so a path is pickled there and loaded on the daemon's side. A
:class:`~neurotrack.waypoints.WaypointPath` keeps its per-tick tables as plain Python
floats (numpy indexing costs ~1 us a query, see ``WaypointPath.__init__``); pickled
as they are, a 138 000-sample path is 25 MB of float objects that took 120-131 ms to
load, a stall of several control ticks. :class:`PathTables` holds the same numbers as
numpy arrays only (16 MB, loaded in 2-3 ms: one copy per array),
and ``WaypointPath.assemble(tables)`` makes the plain-float tables from them in
steps of a few thousand rows, which the daemon spreads over its ticks. Every number
is the one the worker computed, so the path answers every query exactly as the one
built (``WaypointPath.tables`` and ``assemble`` are inverse).
"""

from __future__ import annotations

from dataclasses import dataclass

from neurotrack.path_geometry import FloatArray
from neurotrack.path_query import ChordArrays
from neurotrack.speed_profile import PathLimits

__all__ = ["PathTables"]


@dataclass(frozen=True, slots=True)
class PathTables:
    """A :class:`~neurotrack.waypoints.WaypointPath`'s state, as arrays.

    Attributes:
        limits: the limits it was built with.
        pieces: the geometry's pieces, one row each (s0, length, x0, y0, theta0,
            kappa0, dkappa/ds).
        s_nodes: arc length of every node [m].
        v_nodes: profile speed at every node [m/s].
        accel: constant acceleration of every cell [m/s^2].
        t_nodes: time at every node [s].
        x_nodes: node positions east [m].
        y_nodes: node positions north [m].
        index: the nearest-chord index of the node polyline.
        waypoint_s: arc length where each input waypoint is passed [m].
        waypoint_hold_s: how long the path waits at each [s].
        waypoint_accept_m: within what distance each counts as reached [m].
    """

    limits: PathLimits
    pieces: FloatArray
    s_nodes: FloatArray
    v_nodes: FloatArray
    accel: FloatArray
    t_nodes: FloatArray
    x_nodes: FloatArray
    y_nodes: FloatArray
    index: ChordArrays
    waypoint_s: tuple[float, ...]
    waypoint_hold_s: tuple[float, ...]
    waypoint_accept_m: tuple[float, ...]

    @property
    def nodes(self) -> int:
        """How many arc-length nodes the path has."""
        return len(self.s_nodes)
