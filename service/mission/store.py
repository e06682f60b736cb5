"""The mission on disk: one JSON file, replaced atomically, reloaded at start-up.

``save`` writes the whole mission to a temporary file in the same directory,
fsyncs it, renames it over the store file and fsyncs the directory, so after a
crash or power loss at any moment the file holds either the old mission or the
new one, never a mix (POSIX rename is atomic within a file system). A leftover
temporary file from such a crash is ignored by ``load`` and replaced by the
next ``save``.

The file stores the converted waypoints next to the items, because the origin
they were converted around may not be known yet when the daemon restarts; the
origin used is stored too. ``load`` checks everything it reads: a corrupt or
hand-edited file raises :class:`MissionStoreError` naming the file and the
problem, and never yields a half-valid mission.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .model import Mission, MissionItem, check_item

__all__ = ["FORMAT_VERSION", "MissionStore", "MissionStoreError"]

FORMAT_VERSION = 1
JSON_CHUNK = 200  # list entries per json C call when the store writes (encode_json)
_ITEM_FIELDS = (
    "seq", "frame", "command", "x", "y", "z",
    "param1", "param2", "param3", "param4", "current", "autocontinue",
)
_INT_FIELDS = frozenset({"seq", "frame", "command", "current", "autocontinue"})


class MissionStoreError(Exception):
    """The store file cannot be read or written; the message names the file and why."""


class MissionStore:
    """Keeps one mission in one file.

    Args:
        path: the store file (e.g. ``<state-dir>/mission.json``); its directory
            is created on the first save.
        before_rename: fault-injection hook for tests, called with the written
            temporary file just before it is renamed over ``path``.
    """

    def __init__(self, path: Path, *, before_rename: Callable[[Path], None] | None = None) -> None:
        self.path = Path(path)
        self._before_rename = before_rename

    @property
    def temp_path(self) -> Path:
        """Where ``save`` writes before renaming."""
        return self.path.with_name(self.path.name + ".tmp")

    def load(self) -> Mission | None:
        """The stored mission, or None if there is no store file.

        Raises:
            MissionStoreError: the file exists but is unreadable or invalid.
        """
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise MissionStoreError(f"{self.path}: cannot read: {exc}") from exc
        try:
            return mission_from_dict(json.loads(text))
        except (ValueError, TypeError, KeyError) as exc:
            raise MissionStoreError(f"{self.path}: corrupt mission store: {exc}") from exc

    def save(self, mission: Mission) -> None:
        """Replace the stored mission atomically (temp file, fsync, rename, fsync dir).

        Raises:
            MissionStoreError: the file could not be written; the old one is intact.
        """
        data = encode_json(mission_to_dict(mission)).encode("utf-8")
        tmp = self.temp_path
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.write(fd, data)
                os.fsync(fd)
            finally:
                os.close(fd)
            if self._before_rename is not None:
                self._before_rename(tmp)
            os.replace(tmp, self.path)
            _fsync_dir(self.path.parent)
        except OSError as exc:
            raise MissionStoreError(f"{self.path}: cannot save the mission: {exc}") from exc


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def encode_json(data: dict[str, Any], chunk: int = JSON_CHUNK) -> str:
    """``json.dumps(data)``, byte for byte, with long lists encoded ``chunk`` entries at
    a time.

    The store writes in a worker thread. With ``indent`` json runs its pure-Python
    encoder (47 ms for 2000 items), without it one C call (14 ms) that holds the GIL
    throughout; either way the event loop waited for the GIL and missed ticks during
    a 2000-item upload. In chunks of 200: 8.6 ms in all, in 30 C calls.
    """
    fields = []
    for key, value in data.items():
        if isinstance(value, list) and len(value) > chunk:
            parts = (json.dumps(value[lo : lo + chunk])[1:-1]
                     for lo in range(0, len(value), chunk))
            text = "[" + ", ".join(parts) + "]"
        else:
            text = json.dumps(value)
        fields.append(f"{json.dumps(key)}: {text}")
    return "{" + ", ".join(fields) + "}"


def mission_to_dict(mission: Mission) -> dict[str, Any]:
    """A mission as JSON-ready data (NaN params are written as JSON ``NaN``)."""
    return {
        "format": "neurotrack-mission",
        "version": FORMAT_VERSION,
        "start_seq": mission.start_seq,
        "local_int_scale": mission.local_int_scale,
        "origin": (
            None
            if mission.origin_lat_deg is None
            else {"lat_deg": mission.origin_lat_deg, "lon_deg": mission.origin_lon_deg}
        ),
        "items": [{name: getattr(it, name) for name in _ITEM_FIELDS} for it in mission.items],
        "waypoints_enu": [list(p) for p in mission.waypoints_enu],
        "waypoint_seqs": list(mission.waypoint_seqs),
    }


def mission_from_dict(data: Any) -> Mission:
    """The inverse of :func:`mission_to_dict`, checking every field.

    Raises:
        ValueError: naming the first bad field.
    """
    if not isinstance(data, dict) or data.get("format") != "neurotrack-mission":
        raise ValueError("not a neurotrack mission file (no 'format: neurotrack-mission')")
    if data.get("version") != FORMAT_VERSION:
        raise ValueError(f"unsupported version {data.get('version')!r} (want {FORMAT_VERSION})")
    items = tuple(_item(raw, i) for i, raw in enumerate(_list(data, "items")))
    points = tuple(_point(raw, i) for i, raw in enumerate(_list(data, "waypoints_enu")))
    seqs = tuple(_int(raw, f"waypoint_seqs[{i}]") for i, raw in enumerate(
        _list(data, "waypoint_seqs")))
    if len(seqs) != len(points):
        raise ValueError(f"{len(points)} waypoints_enu but {len(seqs)} waypoint_seqs")
    if any(not 0 <= s < len(items) for s in seqs):
        raise ValueError("waypoint_seqs refer to items that do not exist")
    start = _int(data.get("start_seq"), "start_seq")
    if items and not 0 <= start < len(items):
        raise ValueError(f"start_seq {start} is not an item of the mission")
    origin = data.get("origin")
    if origin is not None and not isinstance(origin, dict):
        raise ValueError("origin must be null or {lat_deg, lon_deg}")
    scale = data.get("local_int_scale")
    if scale is not None and scale not in (1e4, 1e7):
        raise ValueError(f"local_int_scale must be 1e4, 1e7 or null, got {scale!r}")
    return Mission(
        items=items, waypoints_enu=points, waypoint_seqs=seqs, start_seq=start,
        local_int_scale=None if scale is None else float(scale),
        origin_lat_deg=None if origin is None else _finite(origin.get("lat_deg"), "origin"),
        origin_lon_deg=None if origin is None else _finite(origin.get("lon_deg"), "origin"),
    )


def _list(data: dict[str, Any], key: str) -> list[Any]:
    value = data.get(key)
    if not isinstance(value, list):
        raise ValueError(f"{key} must be a list, got {type(value).__name__}")
    return value


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{where} must be an integer, got {value!r}")
    return value


def _finite(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _item(raw: Any, index: int) -> MissionItem:
    if not isinstance(raw, dict):
        raise ValueError(f"items[{index}] must be an object")
    missing = [name for name in _ITEM_FIELDS if name not in raw]
    if missing:
        raise ValueError(f"items[{index}] lacks {', '.join(missing)}")
    values: dict[str, Any] = {}
    for name in _ITEM_FIELDS:
        where = f"items[{index}].{name}"
        value = raw[name]
        if name in _INT_FIELDS:
            values[name] = _int(value, where)
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where} must be a number, got {value!r}")
        else:
            values[name] = float(value)
    if values["seq"] != index:
        raise ValueError(f"items[{index}].seq is {values['seq']}")
    item = MissionItem(**values)
    problem = check_item(item)
    if problem is not None:
        raise ValueError(problem.reason)
    return item


def _point(raw: Any, index: int) -> tuple[float, float]:
    if not isinstance(raw, list) or len(raw) != 2:
        raise ValueError(f"waypoints_enu[{index}] must be [x, y]")
    where = f"waypoints_enu[{index}]"
    return _finite(raw[0], where), _finite(raw[1], where)
