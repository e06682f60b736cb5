"""The daemon's mission: what was uploaded, and the waypoints it drives, in local ENU.

A :class:`Mission` keeps the items exactly as they were uploaded (for download)
next to what the daemon drives: the NAV_WAYPOINT items converted to local ENU
metres at upload time (local MAV_FRAME_LOCAL_NED items through
``neurotrack.frames``, global ones through ``neurotrack.link.geodesy``, ArduPilot's
own conversion, around the autopilot's GPS_GLOBAL_ORIGIN, so a waypoint is where the
autopilot's local frame puts it). An ArduPilot-style home item (seq 0, global
frame, NAV_WAYPOINT) is kept but never driven, and needs no origin; ArduPilot
always reports its home as such an item 0, so a mission downloaded from it never
drives to home.

What each waypoint asks beyond its position (:attr:`Mission.waypoint_options`):
NAV_WAYPOINT param1 is a hold time [s] (the path stops there, waits, goes on) and
param2 an acceptance radius [m] (0: the configured one); a MAV_CMD_DO_CHANGE_SPEED
item sets the cruise speed (param2 [m/s]; -1 no change, -2 back to the configured
speed) of every leg after it, from the leg to the next waypoint on, as ArduPilot
runs a DO command once the waypoint before it is reached. Any other command is
refused with MAV_MISSION_UNSUPPORTED, naming it.

The checks an item must pass (:func:`check_item`) live here too, shared by the
server, the store and the waypoint file readers, so a file that reads cleanly is
never refused by the daemon for its content.

The MAVLink server that fills it is :class:`~.missions.MissionServer`;
``missions`` re-exports these types, so the daemon imports everything from there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.frames import xy_ned_to_enu
from neurotrack.link.geodesy import latlon_to_enu
from neurotrack.waypoints import WaypointOptions

from ..transports.base import GlobalOrigin
from .protocol import (
    CMD_DO_CHANGE_SPEED,
    CMD_NAV_WAYPOINT,
    COMMAND_FRAMES,
    FRAME_LOCAL_NED,
    LOCAL_FRAMES,
    MAX_RANGE_M,
    RESULT_DENIED,
    RESULT_INVALID_PARAM1,
    RESULT_INVALID_PARAM2,
    RESULT_INVALID_PARAM5_X,
    RESULT_INVALID_PARAM6_Y,
    RESULT_INVALID_PARAM7,
    RESULT_INVALID_SEQUENCE,
    RESULT_UNSUPPORTED,
    RESULT_UNSUPPORTED_FRAME,
    SUPPORTED_COMMANDS,
    SUPPORTED_FRAMES,
    MissionItem,
    command_name,
)

__all__ = [
    "EMPTY_MISSION",
    "ItemProblem",
    "Mission",
    "MissionItem",
    "MissionRejectedError",
    "build_mission",
    "check_item",
    "check_item_kind",
    "check_item_values",
    "mission_options",
    "origin_moved_m",
    "reconvert",
]


# --- item validation (shared by the server, the store and the file readers) -----------


@dataclass(frozen=True, slots=True)
class ItemProblem:
    """Why an item is refused: the MAV_MISSION_RESULT to answer and a sentence for people."""

    result: int
    reason: str


#: DO_CHANGE_SPEED param2 values that are not a speed (MAVLink: -1 no change,
#: -2 back to the vehicle's default).
SPEED_NO_CHANGE = -1.0
SPEED_DEFAULT = -2.0


def check_item_kind(item: MissionItem) -> ItemProblem | None:
    """Frame, command and parameter checks, possible as soon as an item arrives."""
    if item.command not in SUPPORTED_COMMANDS:
        return ItemProblem(
            RESULT_UNSUPPORTED,
            f"item {item.seq}: {command_name(item.command)} ({item.command}) is not "
            f"supported (only MAV_CMD_NAV_WAYPOINT ({CMD_NAV_WAYPOINT}) and "
            f"MAV_CMD_DO_CHANGE_SPEED ({CMD_DO_CHANGE_SPEED}))",
        )
    frames = SUPPORTED_FRAMES if item.command == CMD_NAV_WAYPOINT else COMMAND_FRAMES
    if item.frame not in frames:
        return ItemProblem(
            RESULT_UNSUPPORTED_FRAME,
            f"item {item.seq}: frame {item.frame} is not supported (global 0, 3, 5, 6 "
            f"or {FRAME_LOCAL_NED}, MAV_FRAME_LOCAL_NED)",
        )
    for index, value in enumerate(item.params(), start=1):
        if math.isinf(value):
            return ItemProblem(
                mavlink2.MAV_MISSION_INVALID_PARAM1 + index - 1,
                f"item {item.seq}: param{index} is {value}",
            )
    if item.command == CMD_DO_CHANGE_SPEED:
        return _check_speed(item)
    if item.is_home:
        return None  # a home item's params are not used
    return _check_waypoint_params(item)


def _check_waypoint_params(item: MissionItem) -> ItemProblem | None:
    if item.param1 < 0.0:  # (NaN: no hold)
        return ItemProblem(RESULT_INVALID_PARAM1, (
            f"item {item.seq}: hold time (param1) {item.param1:g} s must be >= 0"))
    if item.param2 < 0.0:  # (NaN or 0: the configured acceptance radius)
        return ItemProblem(RESULT_INVALID_PARAM2, (
            f"item {item.seq}: acceptance radius (param2) {item.param2:g} m must be >= 0"))
    return None


def _check_speed(item: MissionItem) -> ItemProblem | None:
    speed = item.param2
    if speed > 0.0 or speed in (SPEED_NO_CHANGE, SPEED_DEFAULT):
        return None
    return ItemProblem(RESULT_INVALID_PARAM2, (
        f"item {item.seq}: MAV_CMD_DO_CHANGE_SPEED speed (param2) {speed:g} m/s: must be "
        "> 0, or -1 (no change) or -2 (back to the configured speed)"))


_INT32_MAX = 2**31 - 1


def check_item_values(item: MissionItem) -> ItemProblem | None:
    """Coordinate checks on a decoded item (natural units): finite, in range.

    Only a NAV_WAYPOINT has a position; other commands' x, y, z are not used, but
    in a global frame they must still fit the degE7 int32 of a download's
    MISSION_ITEM_INT (found by the fuzz suite: a DO_CHANGE_SPEED with x = 532178 was
    stored, and every download of it raised).
    """
    if item.command != CMD_NAV_WAYPOINT:
        if item.frame not in LOCAL_FRAMES:  # global, or MAV_FRAME_MISSION: sent as int32
            for name, value, result in (("x", item.x, RESULT_INVALID_PARAM5_X),
                                        ("y", item.y, RESULT_INVALID_PARAM6_Y)):
                if not (math.isfinite(value) and abs(value) * 1e7 <= _INT32_MAX):
                    return ItemProblem(result, (
                        f"item {item.seq}: {name} {value} does not fit MISSION_ITEM_INT"))
        return None
    if not math.isfinite(item.x):
        return ItemProblem(RESULT_INVALID_PARAM5_X, f"item {item.seq}: x is {item.x}")
    if not math.isfinite(item.y):
        return ItemProblem(RESULT_INVALID_PARAM6_Y, f"item {item.seq}: y is {item.y}")
    if not math.isfinite(item.z):
        return ItemProblem(RESULT_INVALID_PARAM7, f"item {item.seq}: z is {item.z}")
    if item.is_global:
        if not -90.0 <= item.x <= 90.0:
            return ItemProblem(
                RESULT_INVALID_PARAM5_X,
                f"item {item.seq}: latitude {item.x} is outside [-90, 90] degrees",
            )
        if not -180.0 <= item.y <= 180.0:
            return ItemProblem(
                RESULT_INVALID_PARAM6_Y,
                f"item {item.seq}: longitude {item.y} is outside [-180, 180] degrees",
            )
        return None
    for name, value, result in (
        ("x (north)", item.x, RESULT_INVALID_PARAM5_X),
        ("y (east)", item.y, RESULT_INVALID_PARAM6_Y),
    ):
        if abs(value) > MAX_RANGE_M:
            return ItemProblem(
                result,
                f"item {item.seq}: local {name} {value} m is farther than {MAX_RANGE_M:g} m",
            )
    return None


def check_item(item: MissionItem) -> ItemProblem | None:
    """Every check that does not need the origin: kind first, then values."""
    return check_item_kind(item) or check_item_values(item)


class MissionRejectedError(ValueError):
    """An uploaded mission that cannot be accepted; carries the MAV_MISSION_RESULT."""

    def __init__(self, problem: ItemProblem) -> None:
        super().__init__(problem.reason)
        self.result = problem.result
        self.reason = problem.reason


@dataclass(frozen=True, slots=True)
class Mission:
    """The active mission.

    Attributes:
        items: every item exactly as uploaded (x/y in natural units: deg or NED m).
        waypoints_enu: the driven NAV_WAYPOINT items as (x east [m], y north [m]).
        waypoint_seqs: the item seq of each entry of ``waypoints_enu``.
        start_seq: the item to start from (MISSION_SET_CURRENT); the first driven
            waypoint unless changed.
        local_int_scale: counts per metre for local x/y in MISSION_ITEM_INT replies;
            None: send local items as MISSION_ITEM (floats).
        origin_lat_deg: latitude of the autopilot's origin the driven waypoints are
            placed around [deg]: global items were converted around it, local ones
            are metres from it; None if it was not known (or nothing is driven).
        origin_lon_deg: longitude of that origin [deg].
    """

    items: tuple[MissionItem, ...] = ()
    waypoints_enu: tuple[tuple[float, float], ...] = ()
    waypoint_seqs: tuple[int, ...] = ()
    start_seq: int = 0
    local_int_scale: float | None = 1e4
    origin_lat_deg: float | None = None
    origin_lon_deg: float | None = None

    @property
    def is_empty(self) -> bool:
        """True for a cleared mission (no items at all)."""
        return not self.items

    @property
    def start_index(self) -> int:
        """Index into ``waypoints_enu`` of the first waypoint at or after ``start_seq``."""
        for index, seq in enumerate(self.waypoint_seqs):
            if seq >= self.start_seq:
                return index
        return len(self.waypoint_seqs)

    @property
    def waypoint_options(self) -> tuple[WaypointOptions, ...]:
        """What each entry of ``waypoints_enu`` asks beyond its position: its hold time
        and acceptance radius (NAV_WAYPOINT param1, param2) and the speed of the leg to
        it (the last MAV_CMD_DO_CHANGE_SPEED before it), see :func:`mission_options`."""
        return mission_options(self.items, self.waypoint_seqs)

    @property
    def active_waypoints_enu(self) -> tuple[tuple[float, float], ...]:
        """The waypoints still to drive, from ``start_seq`` on (x east, y north) [m]."""
        return self.waypoints_enu[self.start_index :]

    def with_start(self, seq: int) -> Mission:
        """This mission starting at item ``seq`` (the home item maps to the first waypoint).

        Raises:
            MissionRejectedError: ``seq`` is not an item of this mission (INVALID_SEQUENCE).
        """
        if not 0 <= seq < len(self.items):
            raise MissionRejectedError(ItemProblem(
                RESULT_INVALID_SEQUENCE,
                f"item {seq} does not exist (mission has {len(self.items)} items)",
            ))
        if self.items[seq].is_home:
            seq = self.waypoint_seqs[0] if self.waypoint_seqs else seq
        return dataclasses.replace(self, start_seq=seq)


EMPTY_MISSION = Mission()


def mission_options(items: Sequence[MissionItem], waypoint_seqs: Sequence[int]
                    ) -> tuple[WaypointOptions, ...]:
    """The :class:`~neurotrack.waypoints.WaypointOptions` of each driven waypoint.

    Hold time: NAV_WAYPOINT param1 [s] (0 or NaN: none). Acceptance radius: param2
    [m] (0 or NaN: the configured one). Speed: the cruise speed in force on the way
    to it, set by the last DO_CHANGE_SPEED item before it (param2 > 0 [m/s]; -2 back
    to the configured speed; -1 no change). The items must have passed
    :func:`check_item_kind`.
    """
    wanted = set(waypoint_seqs)
    speed: float | None = None
    out: list[WaypointOptions] = []
    for item in items:
        if item.command == CMD_DO_CHANGE_SPEED:
            if item.param2 > 0.0:
                speed = item.param2
            elif item.param2 == SPEED_DEFAULT:
                speed = None
        elif item.seq in wanted:
            hold = item.param1 if item.param1 > 0.0 else 0.0  # (NaN compares False)
            accept = item.param2 if item.param2 > 0.0 else None
            out.append(WaypointOptions(hold_s=hold, accept_radius_m=accept, speed_mps=speed))
    return tuple(out)

#: An origin that moved less than this is the same origin [m].
ORIGIN_TOLERANCE_M = 0.01


def origin_moved_m(mission: Mission, origin: GlobalOrigin) -> float:
    """How far ``origin`` lies from the one the mission's waypoints are placed
    around [m]; 0 for a mission that has none recorded."""
    dx, dy = _origin_shift(mission, origin)
    return math.hypot(dx, dy)


def _origin_shift(mission: Mission, origin: GlobalOrigin) -> tuple[float, float]:
    """Where the mission's recorded origin lies in ``origin``'s local frame (ENU) [m];
    (0, 0) if it has none recorded."""
    if mission.origin_lat_deg is None or mission.origin_lon_deg is None:
        return 0.0, 0.0
    return latlon_to_enu(mission.origin_lat_deg, mission.origin_lon_deg, origin.lat_deg,
                         origin.lon_deg)


def needs_origin_recorded(mission: Mission) -> bool:
    """True for a mission that drives local waypoints with no origin recorded (it was
    accepted before the autopilot's origin was known): the first origin heard is the
    one its metres are from."""
    return mission.origin_lat_deg is None and any(
        it.is_waypoint and not it.is_global for it in mission.items
    ) and bool(mission.waypoint_seqs)


def reconvert(mission: Mission, origin: GlobalOrigin) -> Mission:
    """The same mission placed around a new origin (an EKF origin reset, or the new
    origin an autopilot sets where it boots again), so every waypoint stays where it
    is on Earth: global ones converted again from their latitude and longitude, local
    ones moved by the shift between the two origins. Local waypoints are metres from
    the origin *that was the autopilot's when they were accepted*; driven unmoved
    after a reboot mid-mission they would all lie as far off as the rover had driven.

    A mission that no longer fits (a waypoint beyond MAX_RANGE_M of the new origin)
    keeps its items, for download, but has no waypoints to drive.
    """
    dx, dy = _origin_shift(mission, origin)
    try:
        fresh = build_mission(mission.items, origin, mission.local_int_scale)
        by_seq = dict(zip(mission.waypoint_seqs, mission.waypoints_enu, strict=True))
        local = {it.seq for it in mission.items if it.is_waypoint and not it.is_global}
        points = []
        for seq, converted in zip(fresh.waypoint_seqs, fresh.waypoints_enu, strict=True):
            if seq not in local or seq not in by_seq:
                points.append(converted)
                continue
            x, y = by_seq[seq][0] + dx, by_seq[seq][1] + dy
            if math.hypot(x, y) > MAX_RANGE_M:
                raise MissionRejectedError(ItemProblem(
                    RESULT_INVALID_PARAM5_X,
                    f"item {seq} lies {math.hypot(x, y):.0f} m from the new origin"))
            points.append((x, y))
    except MissionRejectedError:
        return dataclasses.replace(mission, waypoints_enu=(), waypoint_seqs=(),
                                   origin_lat_deg=origin.lat_deg,
                                   origin_lon_deg=origin.lon_deg)
    return dataclasses.replace(fresh, waypoints_enu=tuple(points), start_seq=mission.start_seq,
                               origin_lat_deg=origin.lat_deg, origin_lon_deg=origin.lon_deg)


def with_origin(mission: Mission, origin: GlobalOrigin) -> Mission:
    """``mission`` with ``origin`` recorded as the one its waypoints are placed
    around, nothing moved (see :func:`needs_origin_recorded`)."""
    return dataclasses.replace(mission, origin_lat_deg=origin.lat_deg,
                               origin_lon_deg=origin.lon_deg)


def build_mission(
    items: Sequence[MissionItem], origin: GlobalOrigin | None, local_int_scale: float | None
) -> Mission:
    """Validate decoded items and convert the driven ones to local ENU.

    Args:
        items: items with seq 0..n-1 in order, x/y in natural units.
        origin: the autopilot's GPS_GLOBAL_ORIGIN, or None while it is unknown.
        local_int_scale: see :attr:`Mission.local_int_scale`.

    Raises:
        MissionRejectedError: a bad item (its result and reason), a global waypoint
            while the origin is unknown (MAV_MISSION_DENIED), or a waypoint
            farther than MAX_RANGE_M from the origin.
    """
    points: list[tuple[float, float]] = []
    seqs: list[int] = []
    for index, item in enumerate(items):
        if item.seq != index:
            raise MissionRejectedError(ItemProblem(
                RESULT_INVALID_SEQUENCE, f"item {index} carries seq {item.seq}"
            ))
        problem = check_item(item)
        if problem is not None:
            raise MissionRejectedError(problem)
        if not item.is_waypoint:
            continue
        points.append(_to_enu(item, origin))
        seqs.append(item.seq)
    placed = bool(seqs) and origin is not None  # the origin the waypoints are around
    return Mission(
        items=tuple(items),
        waypoints_enu=tuple(points),
        waypoint_seqs=tuple(seqs),
        start_seq=seqs[0] if seqs else 0,
        local_int_scale=local_int_scale,
        origin_lat_deg=origin.lat_deg if placed and origin else None,
        origin_lon_deg=origin.lon_deg if placed and origin else None,
    )


def _to_enu(item: MissionItem, origin: GlobalOrigin | None) -> tuple[float, float]:
    if not item.is_global:
        return xy_ned_to_enu(item.x, item.y)
    if origin is None:
        raise MissionRejectedError(ItemProblem(
            RESULT_DENIED,
            f"item {item.seq} is global but the autopilot's origin "
            "(GPS_GLOBAL_ORIGIN) is not known yet",
        ))
    x_m, y_m = latlon_to_enu(item.x, item.y, origin.lat_deg, origin.lon_deg)
    if math.hypot(x_m, y_m) > MAX_RANGE_M:
        raise MissionRejectedError(ItemProblem(
            RESULT_INVALID_PARAM5_X,
            f"item {item.seq} lies {math.hypot(x_m, y_m):.0f} m from the origin "
            f"(at most {MAX_RANGE_M:g} m)",
        ))
    return x_m, y_m
