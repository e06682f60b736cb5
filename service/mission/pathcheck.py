"""Can an uploaded mission be driven? The path-build check run before it is stored.

An accepted mission is persisted and reloaded at every restart, so a mission whose
path cannot be built, or costs more than the path-build budget
(:data:`neurotrack.waypoints.MAX_PATH_NODES`), must be refused at upload time, not
found out when the daemon tries to drive it. :func:`path_problem` shapes the path
through the whole mission from rest (pieces only, no nodes: about 45 us a waypoint,
so 90 ms for a 2000-item mission; the server runs it off the event loop) and names
what is wrong, with the MISSION_ACK result that says it:

* over the budget: ``MAV_MISSION_NO_SPACE`` ("the path needs N samples for X km,
  over the limit of M");
* undrivable (a corner that reverses on itself): ``MAV_MISSION_INVALID``;
* a MAV_CMD_DO_CHANGE_SPEED faster than the rover's limit (``limits.max_speed_mps``):
  ``MAV_MISSION_INVALID_PARAM2``, naming the item and the limit (a leg speed is
  honoured within the configured limits, never clamped in silence).

The whole mission is checked, not only from its current item, because a later
MISSION_SET_CURRENT may start it from the first item; a path from a later item
passes fewer corners and costs less. The daemon's path starts at the rover's
position with a start-up turn: ``START_MARGIN_NODES`` keeps room for that first
leg (a straight costs a few nodes whatever its length) and turn.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.waypoints import (
    MAX_PATH_NODES,
    MERGE_DISTANCE_M,
    PathBudgetError,
    PathLimits,
    path_nodes,
)

from .model import Mission
from .protocol import CMD_DO_CHANGE_SPEED, RESULT_INVALID_PARAM2, RESULT_NO_SPACE

__all__ = ["RESULT_INVALID", "START_MARGIN_NODES", "PathCheck", "PathProblem", "path_problem"]

RESULT_INVALID = mavlink2.MAV_MISSION_INVALID  # 5
#: Nodes kept free for the rover's first leg and start-up turn (measured: a takeover
#: turn at 2 m/s plus the ramp costs under 1000).
START_MARGIN_NODES = 2_000

PathProblem = tuple[int, str]  # (MISSION_ACK result, reason)


def path_problem(mission: Mission, limits: PathLimits,
                 budget: int = MAX_PATH_NODES - START_MARGIN_NODES,
                 max_speed_mps: float = math.inf) -> PathProblem | None:
    """Why the mission's path cannot be built within ``budget`` nodes, or None if it can.

    Args:
        mission: the mission as it would be stored.
        limits: the daemon's path limits (config ``path``).
        budget: the most nodes its path may need.
        max_speed_mps: the fastest a DO_CHANGE_SPEED may ask for (config
            ``limits.max_speed_mps``) [m/s].
    """
    for item in mission.items:
        if item.command == CMD_DO_CHANGE_SPEED and item.param2 > max_speed_mps:
            return RESULT_INVALID_PARAM2, (
                f"item {item.seq}: MAV_CMD_DO_CHANGE_SPEED {item.param2:g} m/s is faster "
                f"than limits.max_speed_mps ({max_speed_mps:g} m/s)")
    points = mission.waypoints_enu
    if _distinct(points) < 2:
        return None  # one place to go: the path is the rover's leg to it
    try:
        nodes = path_nodes(points, limits, mission.waypoint_options,
                           [f"item {seq}" for seq in mission.waypoint_seqs])
    except ValueError as exc:
        return RESULT_INVALID, f"path cannot be built: {exc}"
    if nodes > budget:
        length_m = _polyline_m(points)
        return RESULT_NO_SPACE, str(PathBudgetError(nodes, budget, length_m))
    return None


@dataclass(frozen=True, slots=True)
class PathCheck:
    """:func:`path_problem` with fixed settings: a picklable check (a worker process runs it).

    Attributes:
        limits: the daemon's path limits (config ``path``).
        max_speed_mps: the fastest a DO_CHANGE_SPEED may ask for [m/s].
    """

    limits: PathLimits
    max_speed_mps: float = math.inf

    def __call__(self, mission: Mission) -> PathProblem | None:
        """Why ``mission``'s path cannot be built (see :func:`path_problem`), or None."""
        return path_problem(mission, self.limits, max_speed_mps=self.max_speed_mps)


def _distinct(points: tuple[tuple[float, float], ...]) -> int:
    """How many points remain after merging near-duplicates (at most 2 counted)."""
    if not points:
        return 0
    x0, y0 = points[0]
    for x, y in points[1:]:
        if (x - x0) ** 2 + (y - y0) ** 2 >= MERGE_DISTANCE_M**2:
            return 2
    return 1


def _polyline_m(points: tuple[tuple[float, float], ...]) -> float:
    return sum(math.hypot(bx - ax, by - ay)
               for (ax, ay), (bx, by) in itertools.pairwise(points))
