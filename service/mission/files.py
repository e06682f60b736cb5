"""Waypoint files: QGC WPL 110, YAML, CSV and QGroundControl .plan, with validation.

Every reader returns the mission as :class:`MissionItem` values, exactly as they
will go on the wire, or raises :class:`WaypointFileError` naming the file, the
line and what is wrong. Nothing is half-read: the first problem stops the read,
so a caller can validate a whole file before sending anything. The rules are
those of the daemon's server (``model.check_item``), so a file that
reads cleanly is not refused for its content. See docs/MISSIONS.md.

Frames, precisely:

* ``.waypoints`` (QGC WPL 110) carries MAVLink fields verbatim: for frame 1
  (MAV_FRAME_LOCAL_NED) x is **north** and y is **east** [m], as MAVProxy writes
  them; for global frames x/y are latitude/longitude [deg]. Item 0 in a global
  frame with command 16 is the home position (stored, not driven); Mission
  Planner's home line with command 0 is read as 16, as MAVProxy does.
* YAML and CSV are ours and speak ENU: ``x`` is **east**, ``y`` is **north**
  [m]; they become MAV_FRAME_LOCAL_NED items through ``neurotrack.frames``.
  Global ones give ``lat``/``lon`` [deg] and optional ``alt`` [m] relative to
  home; their home item (seq 0, MAV_FRAME_GLOBAL) is ``home:`` (YAML) or else
  the first waypoint.
* ``.plan`` (QGroundControl, JSON) is read only (:mod:`.plan_file`): its planned
  home position becomes item 0, its simple items follow as they are.

Problems are reported in the terms of the file: a YAML ``x: 50000`` is "x (east)
50000 m", not the NED axis it becomes. Before anything is sent, every global
waypoint is checked against the file's home (the daemon drives at most
``MAX_RANGE_M`` from the vehicle's origin, which is where home is on a real
vehicle), so a typo in a latitude is caught on the desk, not by the daemon.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from neurotrack.frames import xy_enu_to_ned, xy_ned_to_enu
from neurotrack.link.geodesy import latlon_to_enu
from neurotrack.link.inputs import (
    MISSION_FILE_BYTES,
    InputError,
    check_yaml,
    clip,
    read_text_bounded,
)

from .model import MissionItem, check_item
from .plan_file import PlanFileError, parse_plan
from .protocol import (
    CMD_NAV_WAYPOINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_LOCAL_NED,
    MAX_ITEMS,
    MAX_RANGE_M,
)

__all__ = [
    "FORMATS",
    "READ_FORMATS",
    "WaypointFile",
    "WaypointFileError",
    "detect_format",
    "format_items",
    "parse_file",
    "parse_text",
    "read_mission_file",
    "read_waypoint_file",
    "write_waypoint_file",
]

FORMATS = ("wpl", "yaml", "csv")  # read and written
READ_FORMATS = (*FORMATS, "plan")  # QGroundControl's .plan is read only
WPL_HEADER = "QGC WPL 110"
_EXTENSIONS = {".waypoints": "wpl", ".wpl": "wpl", ".txt": "wpl", ".yaml": "yaml",
               ".yml": "yaml", ".csv": "csv", ".plan": "plan"}
Where = int | str | None  # a line number, or a place such as "mission.items[2]"
_WPL_FIELDS = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
               "x", "y", "z", "autocontinue")
_WPL_INTS = frozenset({"seq", "current", "frame", "command", "autocontinue"})
# optional per-waypoint keys of YAML/CSV -> NAV_WAYPOINT param
_OPTIONAL = {"hold_s": "param1", "accept_radius_m": "param2"}


class WaypointFileError(ValueError):
    """A waypoint file that cannot be used.

    ``line`` is a 1-based line number, a place in a JSON file (``mission.items[2]``),
    or None for the whole file.
    """

    def __init__(self, source: str, line: Where, message: str) -> None:
        where = source if line is None else (
            f"{source}:{line}" if isinstance(line, int) else f"{source}: {line}")
        super().__init__(f"{where}: {message}")
        self.source = source
        self.line = line
        self.message = message


@dataclasses.dataclass(frozen=True, slots=True)
class WaypointFile:
    """A read and validated waypoint file.

    Attributes:
        items: the mission items, seq 0..n-1, as they go on the wire.
        where: where each item came from (a line, a JSON place; 0/None: added, e.g.
            the home item of a global CSV).
        source: the file's name, for messages.
    """

    items: tuple[MissionItem, ...]
    where: tuple[Where, ...]
    source: str

    def describe(self, seq: int) -> str:
        """``item 3 (line 5)``: an item by its seq and where the file has it."""
        place = self.where[seq] if 0 <= seq < len(self.where) else None
        if isinstance(place, int) and place > 0:
            return f"item {seq} (line {place})"
        if isinstance(place, str):
            return f"item {seq} ({place})"
        return f"item {seq}"

    def in_file_terms(self, text: str) -> str:
        """``text`` with each "item 3" placed in this file: "item 3 (line 5)"."""
        return re.sub(r"\bitem (\d+)\b", lambda m: self.describe(int(m[1])), text)


def detect_format(path: Path, text: str | None = None) -> str:
    """The format of a file, by extension, else by a QGC WPL header.

    Raises:
        WaypointFileError: neither tells.
    """
    fmt = _EXTENSIONS.get(path.suffix.lower())
    if fmt is None and text is not None and text.lstrip().startswith("QGC WPL"):
        fmt = "wpl"
    if fmt is None:
        raise WaypointFileError(str(path), None, (
            f"cannot tell the format from {path.suffix!r}: use .waypoints, .yaml or .csv, "
            "or --format"))
    return fmt


def read_waypoint_file(path: Path, fmt: str | None = None) -> tuple[MissionItem, ...]:
    """Read and validate a waypoint file (format by extension unless given).

    Raises:
        WaypointFileError: unreadable, malformed or invalid, naming the line.
    """
    return read_mission_file(path, fmt).items


def read_mission_file(path: Path, fmt: str | None = None) -> WaypointFile:
    """:func:`read_waypoint_file`, keeping where each item came from."""
    try:  # files saved on Windows may carry a BOM
        text = read_text_bounded(path, MISSION_FILE_BYTES, "mission file", "utf-8-sig")
    except InputError as exc:
        raise WaypointFileError(str(path), None, str(exc).removeprefix(f"{path}: ")) from None
    return parse_file(text, fmt or detect_format(path, text), str(path))


def parse_text(text: str, fmt: str, source: str = "<text>") -> tuple[MissionItem, ...]:
    """Parse and validate file contents in one of :data:`READ_FORMATS`."""
    return parse_file(text, fmt, source).items


def parse_file(text: str, fmt: str, source: str = "<text>") -> WaypointFile:
    """:func:`parse_text`, keeping where each item came from."""
    parsers: dict[str, Callable[[str, str], tuple[list[MissionItem], Sequence[Where]]]] = {
        "wpl": _parse_wpl, "yaml": _parse_yaml, "csv": _parse_csv, "plan": _parse_plan}
    if fmt not in parsers:
        raise WaypointFileError(source, None, f"unknown format {fmt!r} (one of {READ_FORMATS})")
    items, lines = parsers[fmt](text, source)
    _validate(items, lines, source, own_keys=fmt in ("yaml", "csv"))
    return WaypointFile(tuple(items), tuple(lines), source)


# The server's words for a NAV_WAYPOINT param -> the YAML/CSV key the user wrote
_KEY_OF_PARAM = {"hold time (param1)": "hold_s", "acceptance radius (param2)": "accept_radius_m"}


def _validate(items: Sequence[MissionItem], lines: Sequence[Where], source: str,
              own_keys: bool = False) -> None:
    """The server's checks, in the file's terms (``own_keys``: YAML/CSV keys, not params)."""
    for item, line in zip(items, lines, strict=True):
        problem = check_item(item)
        if problem is not None:  # the line says where; "item N" would count the added home
            reason = problem.reason.removeprefix(f"item {item.seq}: ")
            if own_keys:
                for words, key in _KEY_OF_PARAM.items():
                    reason = reason.replace(words, key)
            raise WaypointFileError(source, line or None, reason)
    if not any(it.is_waypoint for it in items):
        raise WaypointFileError(source, None, "empty mission: no waypoint to drive")
    if len(items) > MAX_ITEMS:
        raise WaypointFileError(source, None, f"{len(items)} items; at most {MAX_ITEMS}")
    _check_distance_from_home(items, lines, source)


def _check_distance_from_home(items: Sequence[MissionItem], lines: Sequence[Where],
                              source: str) -> None:
    """Every driven global waypoint within MAX_RANGE_M of the home item, if there is one."""
    home = items[0] if items and items[0].is_home else None
    if home is None:
        return
    for item, line in zip(items[1:], lines[1:], strict=True):
        if not (item.is_global and item.is_waypoint):
            continue
        east, north = latlon_to_enu(item.x, item.y, home.x, home.y)
        distance_m = math.hypot(east, north)
        if distance_m > MAX_RANGE_M:
            raise WaypointFileError(source, line or None, (
                f"waypoint lat {item.x:.7f}, lon {item.y:.7f} is {_km(distance_m)} from home "
                f"(lat {home.x:.7f}, lon {home.y:.7f}); the daemon drives at most "
                f"{_km(MAX_RANGE_M)} from the vehicle's origin, which is at home: a typo in "
                "a coordinate?"))


def _km(metres: float) -> str:
    return f"{metres / 1000.0:.1f} km" if metres >= 1000.0 else f"{metres:.0f} m"


# --- QGroundControl .plan ---------------------------------------------------------------


def _parse_plan(text: str, source: str) -> tuple[list[MissionItem], list[Where]]:
    try:
        items, where = parse_plan(text)
    except PlanFileError as exc:
        raise WaypointFileError(source, exc.where, exc.message) from None
    return items, list(where)


# --- QGC WPL 110 ------------------------------------------------------------------------


def _parse_wpl(text: str, source: str) -> tuple[list[MissionItem], list[int]]:
    rows = text.splitlines()
    if not rows or rows[0].strip() != WPL_HEADER:
        first = rows[0].strip() if rows else ""
        raise WaypointFileError(source, 1, f"bad header {first!r}: want {WPL_HEADER!r}")
    items: list[MissionItem] = []
    lines: list[int] = []
    for number, row in enumerate(rows[1:], start=2):
        if not row.strip() or row.lstrip().startswith("#"):
            continue
        items.append(_wpl_item(row.split(), number, len(items), source))
        lines.append(number)
    return items, lines


def _wpl_item(fields: list[str], line: int, index: int, source: str) -> MissionItem:
    if len(fields) != len(_WPL_FIELDS):
        raise WaypointFileError(source, line, (
            f"{len(fields)} fields; a QGC WPL 110 line has {len(_WPL_FIELDS)}: "
            + " ".join(_WPL_FIELDS)))
    values: dict[str, Any] = {}
    for name, raw in zip(_WPL_FIELDS, fields, strict=True):
        try:
            values[name] = int(raw) if name in _WPL_INTS else float(raw)
        except ValueError:
            kind = "an integer" if name in _WPL_INTS else "a number"
            raise WaypointFileError(source, line,
                                    f"{name} must be {kind}, got {clip(raw)}") from None
    if values["seq"] != index:
        raise WaypointFileError(source, line, f"seq {values['seq']} where {index} was expected")
    if index == 0 and values["command"] == 0:
        values["command"] = CMD_NAV_WAYPOINT  # Mission Planner's home line
    return MissionItem(**values)


def _format_wpl(items: Sequence[MissionItem]) -> str:
    out = [WPL_HEADER]
    for it in items:
        out.append("\t".join([
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            *(_num(v) for v in it.params()), _num(it.x), _num(it.y), _num(it.z),
            str(it.autocontinue),
        ]))
    return "\n".join(out) + "\n"


def _num(value: float) -> str:
    """Shortest text that reads back as the same double ("nan" for NaN)."""
    return repr(float(value))


# --- YAML -------------------------------------------------------------------------------


def _parse_yaml(text: str, source: str) -> tuple[list[MissionItem], list[int]]:
    try:
        check_yaml(text, source)  # depth, aliases, scalar length: before any object is built
    except InputError as exc:
        raise WaypointFileError(source, None, str(exc).removeprefix(f"{source}: ")) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        raise WaypointFileError(source, mark.line + 1 if mark else None,
                                f"bad YAML: {clip(problem)}") from None
    loader = yaml.SafeLoader(text)
    try:
        root = loader.get_single_node()
        if not isinstance(root, yaml.MappingNode):
            raise WaypointFileError(source, _line(root), "want a mapping with frame and waypoints")
        top = _named_keys(loader, root, source)
        unknown = sorted(set(top) - {"frame", "home", "waypoints"})
        if unknown:
            raise WaypointFileError(source, _line(top[unknown[0]][0]), (
                f"unknown key {unknown[0]!r} (frame, home, waypoints)"))
        frame = _yaml_frame(loader, top, source)
        home = _yaml_home(loader, top, frame, source)
        if "waypoints" not in top or not isinstance(top["waypoints"][1], yaml.SequenceNode):
            raise WaypointFileError(source, _line(root), "'waypoints' must be a list")
        rows = [(_line(node), _yaml_row(loader, node, source))
                for node in top["waypoints"][1].value]
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else None
        raise WaypointFileError(source, line, f"bad YAML: {clip(str(exc))}") from exc
    except WaypointFileError:
        raise
    except (ValueError, OverflowError) as exc:  # a value YAML itself cannot build (5000 digits)
        raise WaypointFileError(source, None, f"bad value: {clip(str(exc))}") from None
    finally:
        loader.dispose()
    return _rows_to_items(rows, frame, home, source)


def _named_keys(loader: yaml.SafeLoader, node: yaml.MappingNode, source: str
                ) -> dict[str, tuple[Any, Any]]:
    """A mapping's entries by key; every key must be a name (a string)."""
    out: dict[str, tuple[Any, Any]] = {}
    for k, v in node.value:
        key = loader.construct_object(k) if isinstance(k, yaml.ScalarNode) else None
        if not isinstance(key, str):
            raise WaypointFileError(source, _line(k), f"a key must be a name, got {clip(key)}")
        out[key] = (k, v)
    return out


def _line(node: Any) -> int | None:
    return node.start_mark.line + 1 if node is not None else None


def _yaml_frame(loader: yaml.SafeLoader, top: dict[Any, Any], source: str) -> str:
    if "frame" not in top:
        raise WaypointFileError(source, 1, "missing 'frame: local' or 'frame: global'")
    node = top["frame"][1]
    value = loader.construct_object(node)
    if value not in ("local", "global"):
        raise WaypointFileError(source, _line(node), (
            f"frame must be local or global, got {clip(value)}"))
    return str(value)


def _yaml_home(loader: yaml.SafeLoader, top: dict[Any, Any], frame: str,
               source: str) -> tuple[int | None, dict[str, Any]] | None:
    if "home" not in top:
        return None
    node = top["home"][1]
    if frame != "global":
        raise WaypointFileError(source, _line(node), "home is only for frame: global")
    return _line(node), _yaml_row(loader, node, source)


def _yaml_row(loader: yaml.SafeLoader, node: Any, source: str) -> dict[str, Any]:
    value = loader.construct_object(node, deep=True)
    if isinstance(value, list):
        if len(value) not in (2, 3):
            raise WaypointFileError(source, _line(node),
                                    f"want [x, y] or [lat, lon], got {clip(value)}")
        return {"_pair": value}
    if not isinstance(value, dict):
        raise WaypointFileError(source, _line(node),
                                f"a waypoint must be a mapping, got {clip(value)}")
    return {str(k): v for k, v in value.items()}


# --- CSV --------------------------------------------------------------------------------


def _parse_csv(text: str, source: str) -> tuple[list[MissionItem], list[int]]:
    numbered = [(n, row) for n, row in enumerate(text.splitlines(), start=1)
                if row.strip() and not row.lstrip().startswith("#")]
    if not numbered:
        raise WaypointFileError(source, None, "empty mission: no header and no rows")
    header_line, header_text = numbered[0]
    header = [h.strip() for h in next(csv.reader([header_text]))]
    if {"x", "y"} <= set(header):
        frame = "local"
    elif {"lat", "lon"} <= set(header):
        frame = "global"
    else:
        raise WaypointFileError(source, header_line, (
            f"bad header {header_text!r}: want x,y (local ENU metres) or lat,lon[,alt]"))
    rows = []
    for line, row_text in numbered[1:]:
        cells = [c.strip() for c in next(csv.reader([row_text]))]
        if len(cells) != len(header):
            raise WaypointFileError(source, line, (
                f"{len(cells)} fields; the header has {len(header)}: {','.join(header)}"))
        rows.append((line, dict(zip(header, cells, strict=True))))
    return _rows_to_items(rows, frame, None, source)


# --- rows (YAML/CSV) -> items -----------------------------------------------------------


def _rows_to_items(rows: Sequence[tuple[int | None, dict[str, Any]]], frame: str,
                   home: tuple[int | None, dict[str, Any]] | None,
                   source: str) -> tuple[list[MissionItem], list[int]]:
    if not rows:
        raise WaypointFileError(source, None, "empty mission: no waypoints")
    items: list[MissionItem] = []
    lines: list[int] = []
    if frame == "global":
        line, row = home if home is not None else rows[0]
        lat, lon, alt, _ = _row_values(row, "global", line, source)
        items.append(MissionItem(0, FRAME_GLOBAL, CMD_NAV_WAYPOINT, lat, lon, alt, current=1))
        lines.append(line or 0)
    for line, row in rows:
        a, b, alt, params = _row_values(row, frame, line, source)
        if frame == "local":
            north, east = xy_enu_to_ned(a, b)
            item = MissionItem(len(items), FRAME_LOCAL_NED, CMD_NAV_WAYPOINT, north, east, 0.0)
        else:
            item = MissionItem(len(items), FRAME_GLOBAL_RELATIVE_ALT, CMD_NAV_WAYPOINT, a, b, alt)
        items.append(dataclasses.replace(
            item, param1=params.get("param1", 0.0), param2=params.get("param2", 0.0)))
        lines.append(line or 0)
    return items, lines


def _row_values(row: dict[str, Any], frame: str, line: int | None,
                source: str) -> tuple[float, float, float, dict[str, float]]:
    names = ("x", "y") if frame == "local" else ("lat", "lon")
    if "_pair" in row:
        pair = row["_pair"]
        row = dict(zip((*names, "alt"), pair, strict=False))
    allowed = {*names, *_OPTIONAL} | ({"alt"} if frame == "global" else set())
    for key in row:
        if key not in allowed:
            raise WaypointFileError(source, line, (
                f"unknown key {key!r} for frame {frame} (allowed: {', '.join(sorted(allowed))})"))
    for key in names:
        if key not in row:
            raise WaypointFileError(source, line, f"missing {key!r}")
    a, b = (_number(row[k], k, line, source) for k in names)
    if frame == "local":
        for key, value in ((f"{names[0]} (east)", a), (f"{names[1]} (north)", b)):
            if abs(value) > MAX_RANGE_M:
                raise WaypointFileError(source, line, (
                    f"{key} {value:g} m is farther than {MAX_RANGE_M:g} m from the origin"))
    alt = _number(row.get("alt", 0.0), "alt", line, source)
    params = {_OPTIONAL[k]: _number(row[k], k, line, source) for k in _OPTIONAL if k in row}
    return a, b, alt, params


def _number(value: Any, key: str, line: int | None, source: str) -> float:
    try:
        if isinstance(value, bool):
            raise ValueError
        number = float(value)
    except OverflowError:  # an integer beyond any float
        number = math.inf
    except (TypeError, ValueError):
        raise WaypointFileError(source, line,
                                f"{key} must be a number, got {clip(value)}") from None
    if not math.isfinite(number):
        raise WaypointFileError(source, line, f"{key} must be finite, got {clip(value)}")
    return number


# --- writers ----------------------------------------------------------------------------


def format_items(items: Sequence[MissionItem], fmt: str) -> tuple[str, list[str]]:
    """Mission items as file text in ``fmt``; returns (text, warnings).

    Raises:
        WaypointFileError: the items cannot be expressed in that format (YAML/CSV
            need one frame kind for all waypoints; CSV has no home).
    """
    if fmt == "wpl":
        return _format_wpl(items), []
    driven = [it for it in items if not it.is_home]
    kinds = {it.is_global for it in driven}
    if len(kinds) > 1:
        raise WaypointFileError(fmt, None, "mixed local and global waypoints: use .waypoints")
    if any(it.command != CMD_NAV_WAYPOINT for it in items):
        raise WaypointFileError(fmt, None, "commands other than NAV_WAYPOINT: use .waypoints")
    frame = "global" if kinds == {True} else "local"
    rows = [_item_row(it) for it in driven]
    home = next((_item_row(it) for it in items if it.is_home), None)
    if fmt == "yaml":
        data: dict[str, Any] = {"frame": frame}
        if home is not None:
            data["home"] = home
        data["waypoints"] = rows
        return yaml.safe_dump(data, sort_keys=False, default_flow_style=None), []
    if fmt == "csv":
        names = ["x", "y"] if frame == "local" else ["lat", "lon", "alt"]
        names += [k for k in _OPTIONAL if any(k in r for r in rows)]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n", restval="0")
        writer.writeheader()
        writer.writerows(rows)
        warn = ["CSV has no home: the home item was not written"] if home is not None else []
        return buf.getvalue(), warn
    raise WaypointFileError(fmt, None, f"unknown format {fmt!r} (one of {FORMATS})")


def _item_row(it: MissionItem) -> dict[str, float]:
    if it.is_global:
        row = {"lat": it.x, "lon": it.y, "alt": it.z}
    else:
        east, north = xy_ned_to_enu(it.x, it.y)
        row = {"x": east, "y": north}
    for key, param in _OPTIONAL.items():
        value = getattr(it, param)
        if value != 0.0 and not it.is_home:
            row[key] = value
    return row


def write_waypoint_file(path: Path, items: Sequence[MissionItem],
                        fmt: str | None = None) -> list[str]:
    """Write items to ``path`` (format by extension unless given); returns warnings."""
    text, warnings = format_items(items, fmt or detect_format(path))
    path.write_text(text, encoding="utf-8")
    return warnings
