"""QGroundControl ``.plan`` files (JSON) as mission items.

A plan is what QGroundControl saves from its Plan view::

    {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
     "mission": {"version": 2, "firmwareType": 3, "vehicleType": 10,
                 "plannedHomePosition": [LAT, LON, ALT_AMSL],
                 "items": [{"type": "SimpleItem", "command": 16, "frame": 3,
                            "params": [P1, P2, P3, P4, LAT, LON, ALT],
                            "autoContinue": true, "doJumpId": 1}, ...]},
     "geoFence": {...}, "rallyPoints": {...}}

It becomes what QGroundControl uploads to an ArduPilot vehicle: the planned home
position as item 0 (MAV_FRAME_GLOBAL, command 16, the home item the daemon stores
but does not drive), then each SimpleItem with its command, frame and seven params
as they are (``null``, QGroundControl's "unset", becomes NaN). Complex items
(survey, corridor scan, structure scan) are refused by name: QGroundControl expands
them into waypoints only when it uploads them. Geofence and rally points are not
missions and are ignored. Mission items are located by their index in
``mission.items`` (JSON has no lines worth quoting).
"""

from __future__ import annotations

import json
import math
from typing import Any

from neurotrack.link.inputs import clip

from .protocol import CMD_NAV_WAYPOINT, FRAME_GLOBAL, MissionItem

__all__ = ["PlanFileError", "parse_plan"]

PLAN_MISSION_VERSION = 2  # QGroundControl 3.2 and later


class PlanFileError(ValueError):
    """A plan that cannot be read; ``where`` locates it (a line or ``mission.items[3]``)."""

    def __init__(self, where: int | str | None, message: str) -> None:
        super().__init__(message)
        self.where = where
        self.message = message


def parse_plan(text: str) -> tuple[list[MissionItem], list[int | str]]:
    """The items of a ``.plan`` file and where each came from.

    Raises:
        PlanFileError: not JSON, not a QGroundControl plan, or an item that is not a
            simple item with seven numeric params.
    """
    try:
        root = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(exc.lineno, f"bad JSON: {exc.msg}") from None
    except (RecursionError, ValueError) as exc:  # nested past the stack, or 5000 digits
        raise PlanFileError(None, f"bad JSON: {clip(str(exc))}") from None
    mission = _mission(root)
    home = _home(mission)
    items: list[MissionItem] = [home]
    where: list[int | str] = ["mission.plannedHomePosition"]
    raw = mission.get("items")
    if not isinstance(raw, list):
        raise PlanFileError("mission.items", "want a list of mission items")
    for index, entry in enumerate(raw):
        place = f"mission.items[{index}]"
        items.append(_simple_item(entry, len(items), place))
        where.append(place)
    return items, where


def _mission(root: Any) -> dict[str, Any]:
    if not isinstance(root, dict) or root.get("fileType") != "Plan":
        raise PlanFileError(None, 'not a QGroundControl plan (no "fileType": "Plan")')
    mission = root.get("mission")
    if not isinstance(mission, dict):
        raise PlanFileError("mission", "the plan has no mission")
    version = mission.get("version")
    if version != PLAN_MISSION_VERSION:
        raise PlanFileError("mission.version", (
            f"mission version {version!r}; only version {PLAN_MISSION_VERSION} (QGroundControl "
            "3.2 and later) is read: open the plan in a current QGroundControl and save it"))
    return mission


def _home(mission: dict[str, Any]) -> MissionItem:
    where = "mission.plannedHomePosition"
    value = mission.get("plannedHomePosition")
    if not (isinstance(value, list) and len(value) == 3):
        raise PlanFileError(where, "want [latitude, longitude, altitude]")
    lat, lon, alt = (_number(v, where, i) for i, v in enumerate(value))
    return MissionItem(0, FRAME_GLOBAL, CMD_NAV_WAYPOINT, lat, lon, alt, current=1)


def _simple_item(entry: Any, seq: int, where: str) -> MissionItem:
    if not isinstance(entry, dict):
        raise PlanFileError(where, f"want a mission item (a JSON object), got {entry!r}")
    kind = entry.get("type")
    if kind == "ComplexItem":
        name = entry.get("complexItemType", "complex")
        raise PlanFileError(where, (
            f"a {name} (QGroundControl complex item) is not supported: QGroundControl turns "
            "it into waypoints only when it uploads it; plan it with waypoints instead"))
    if kind != "SimpleItem":
        raise PlanFileError(where, f"unknown item type {kind!r} (want SimpleItem)")
    params = entry.get("params")
    if not (isinstance(params, list) and len(params) == 7):
        raise PlanFileError(where, "want params: [param1, param2, param3, param4, lat/x, "
                                   "lon/y, alt/z]")
    p = [_number(v, where, i, allow_null=True) for i, v in enumerate(params)]
    command, frame = _int(entry, "command", where), _int(entry, "frame", where)
    auto = entry.get("autoContinue", True)
    return MissionItem(seq, frame, command, p[4], p[5], p[6], param1=p[0], param2=p[1],
                       param3=p[2], param4=p[3], autocontinue=int(bool(auto)))


def _int(entry: dict[str, Any], key: str, where: str) -> int:
    value = entry.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise PlanFileError(where, f"{key} must be an integer, got {value!r}")
    return value


def _number(value: Any, where: str, index: int, allow_null: bool = False) -> float:
    if value is None and allow_null:
        return math.nan  # QGroundControl writes null for an unset param
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PlanFileError(where, f"value {index + 1} must be a number, got {value!r}")
    return float(value)
