"""How far the rover got along the stored mission, kept for ``mission.on_start: resume``.

One small JSON file next to the mission store (``<state-dir>/progress.json``)::

    {"format": "neurotrack-progress", "version": 1,
     "mission": "<sha256 of the mission's ENU waypoints>", "waypoint": 3}

``waypoint`` is the index (into the mission's waypoints) of the waypoint the rover
was driving to, so the leg it was on ends there; it equals the number of waypoints
once the mission is complete. The daemon writes it whenever that index changes
(off the event loop, :class:`~neurotrack.service.statefiles.LatestWriter`), which
is a few times per mission. The fingerprint ties it to one mission: after another
upload, or a hand-edited store, it no longer matches and is ignored. A missing or
unreadable file is not an error: resume then starts where the mission's current
item says.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..statefiles import write_atomic

FORMAT = "neurotrack-progress"
VERSION = 1


def mission_fingerprint(waypoints_enu: Sequence[tuple[float, float]]) -> str:
    """A fingerprint of a mission's waypoints (exact floats, in order)."""
    text = ";".join(f"{float(x).hex()},{float(y).hex()}" for x, y in waypoints_enu)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


@dataclass(frozen=True, slots=True)
class Progress:
    """Where the rover was: the waypoint it drove to, in the mission with that fingerprint."""

    mission: str
    waypoint: int


class ProgressStore:
    """Reads and writes ``progress.json``.

    Args:
        path: the file (its folder is created on the first save).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def save(self, progress: Progress) -> None:
        """Replace the file atomically.

        Raises:
            OSError: it could not be written.
        """
        data = {"format": FORMAT, "version": VERSION, "mission": progress.mission,
                "waypoint": progress.waypoint}
        write_atomic(self.path, json.dumps(data).encode("utf-8"))

    def resume_index(self, waypoints_enu: Sequence[tuple[float, float]]) -> int | None:
        """The waypoint to resume at for this mission, or None if nothing usable is stored."""
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            return None
        waypoint = data.get("waypoint")
        if (data.get("version") != VERSION or data.get("mission") != mission_fingerprint(
                waypoints_enu) or isinstance(waypoint, bool) or not isinstance(waypoint, int)
                or not 0 <= waypoint <= len(waypoints_enu)):
            return None
        return waypoint

