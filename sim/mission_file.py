"""Read the local-frame waypoints of a QGC WPL 110 mission file (the demo's checker).

The daemon's own mission reader lives in the service package, which the simulator
must not import; the demo only needs the driven points of its built-in mission to
check the ground truth against, so this reads exactly that: NAV_WAYPOINT (16)
items in MAV_FRAME_LOCAL_NED (1), x north / y east [m], converted to ENU through
``neurotrack.frames``. Anything else in the file is an error naming the line.
"""

from __future__ import annotations

import math
from pathlib import Path

from neurotrack.frames import xy_ned_to_enu
from neurotrack.link.inputs import MISSION_FILE_BYTES, InputError, read_text_bounded

HEADER = "QGC WPL 110"
FRAME_LOCAL_NED = 1
CMD_NAV_WAYPOINT = 16
_FIELDS = 12  # seq current frame command p1 p2 p3 p4 x y z autocontinue


class MissionFileError(ValueError):
    """A mission file this reader cannot use; the message names the line."""


def read_local_waypoints(path: Path) -> list[tuple[float, float]]:
    """The (x east, y north) [m] of every local NAV_WAYPOINT item, in file order.

    Raises:
        MissionFileError: not a QGC WPL 110 file, a malformed line, or an item that
            is not a local-frame NAV_WAYPOINT.
    """
    try:
        lines = read_text_bounded(path, MISSION_FILE_BYTES, "mission file").splitlines()
    except InputError as exc:
        raise MissionFileError(str(exc)) from None
    if not lines or lines[0].strip() != HEADER:
        raise MissionFileError(f"{path}: line 1: expected {HEADER!r}")
    points = [
        _parse_item(path, number, line)
        for number, line in enumerate(lines[1:], start=2)
        if line.strip()
    ]
    if not points:
        raise MissionFileError(f"{path}: no waypoints")
    return points


def _parse_item(path: Path, number: int, line: str) -> tuple[float, float]:
    fields = line.split()
    if len(fields) != _FIELDS:
        raise MissionFileError(f"{path}: line {number}: {len(fields)} fields, expected {_FIELDS}")
    try:
        frame, command = int(fields[2]), int(fields[3])
        x_north, y_east = float(fields[8]), float(fields[9])
    except ValueError as exc:
        raise MissionFileError(f"{path}: line {number}: {exc}") from None
    if frame != FRAME_LOCAL_NED or command != CMD_NAV_WAYPOINT:
        raise MissionFileError(
            f"{path}: line {number}: frame {frame} command {command}; this reader takes only "
            f"local NAV_WAYPOINT items (frame {FRAME_LOCAL_NED}, command {CMD_NAV_WAYPOINT})"
        )
    if not (math.isfinite(x_north) and math.isfinite(y_east)):
        raise MissionFileError(f"{path}: line {number}: x/y must be finite")
    return xy_ned_to_enu(x_north, y_east)
