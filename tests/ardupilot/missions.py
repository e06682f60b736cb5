"""The missions flown on ArduPilot SITL, and the files and items they become.

Each mission is a list of ENU points [m] around the EKF origin (= home, where the
rover stands at boot, facing north); the first point is that start. The daemon gets
a QGC WPL file as ArduPilot tools write it (item 0 = home, not driven; then the
waypoints after the start); ArduPilot's AUTO gets the same waypoints as global
items (its missions have no local frame), placed with ArduPilot's own
``Location::offset``, so both drive to the same points of ArduPilot's frame.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .judge import GeoPoint, geo_from_enu

FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT = 3


@dataclass(frozen=True)
class Mission:
    """A mission: ``points_enu[0]`` is the start (home), the rest are driven in order.

    ``frame``: "local" (a local NED file for the daemon) or "global" (lat/lon).
    """

    name: str
    points_enu: tuple[tuple[float, float], ...]
    frame: str = "local"

    @property
    def waypoints_enu(self) -> tuple[tuple[float, float], ...]:
        """The driven waypoints (after the start)."""
        return self.points_enu[1:]

    @property
    def length_m(self) -> float:
        pts = self.points_enu
        return sum(((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
                   for a, b in itertools.pairwise(pts))

    def geo_points(self, origin: GeoPoint) -> list[GeoPoint]:
        """The driven waypoints as lat/lon, by ArduPilot's rule around ``origin``."""
        return [geo_from_enu(origin, east, north) for east, north in self.waypoints_enu]

    def write_for_daemon(self, path: Path, origin: GeoPoint) -> Path:
        """The file ``neurotrack upload`` gets."""
        if self.frame == "local":
            return write_local_wpl(path, origin, self.waypoints_enu)
        return write_global_wpl(path, origin, self.geo_points(origin))

    def autopilot_items(self, origin: GeoPoint) -> list[tuple[int, float, float]]:
        """(frame, lat, lon) items for ArduPilot's own mission: home, then waypoints."""
        return [(FRAME_GLOBAL, origin.lat_deg, origin.lon_deg),
                *((FRAME_GLOBAL_RELATIVE_ALT, p.lat_deg, p.lon_deg)
                  for p in self.geo_points(origin))]


# The 20 m square, clockwise seen from above: north, east, south, west, back home.
SQUARE = Mission("square", ((0.0, 0.0), (0.0, 20.0), (20.0, 20.0), (20.0, 0.0), (0.0, 0.0)))

# The same square, clockwise, starting east: its first leg is 90 degrees to the
# right of where the rover faces at boot (north).
SQUARE_EAST = Mission("square_east", ((0.0, 0.0), (20.0, 0.0), (20.0, -20.0), (0.0, -20.0),
                                      (0.0, 0.0)))

# The same square, clockwise, starting south and west: its first leg is behind the
# rover (180 degrees from north), and another runs 90 degrees to its left.
SQUARE_SOUTH = Mission("square_south", ((0.0, 0.0), (0.0, -20.0), (-20.0, -20.0),
                                        (-20.0, 0.0), (0.0, 0.0)))
SQUARE_WEST = Mission("square_west", ((0.0, 0.0), (-20.0, 0.0), (-20.0, 20.0), (0.0, 20.0),
                                      (0.0, 0.0)))

# Eight lat/lon waypoints, an octagon of 45-degree turns, clockwise, first leg north.
OCTAGON = Mission("octagon", (
    (0.0, 0.0), (0.0, 12.0), (6.0, 18.0), (14.0, 18.0), (20.0, 12.0), (20.0, 4.0),
    (14.0, -2.0), (6.0, -2.0), (0.0, 4.0)), frame="global")

# An open L: 30 m north, then 10 m east. Its end is far from its start, so a run
# interrupted on the first leg cannot be mistaken for one that has finished.
ELL = Mission("ell", ((0.0, 0.0), (0.0, 30.0), (10.0, 30.0)))

# Far enough for the geodesy to matter: 20 m north, then 300 m north-east, as lat/lon.
# A WGS-84 tangent plane and ArduPilot's sphere put that end ~0.7 m apart here.
LONG_LEG = Mission("long_leg", ((0.0, 0.0), (0.0, 20.0), (212.0, 232.0)), frame="global")

MISSIONS = {m.name: m for m in (SQUARE, SQUARE_EAST, SQUARE_SOUTH, SQUARE_WEST, OCTAGON,
                                 ELL, LONG_LEG)}


def write_local_wpl(path: Path, home: GeoPoint, points_enu: Sequence[tuple[float, float]]) -> Path:
    """QGC WPL as ArduPilot tools write it: item 0 home, then local NED waypoints
    (x north, y east)."""
    lines = ["QGC WPL 110",
             f"0\t1\t0\t16\t0\t0\t0\t0\t{home.lat_deg:.7f}\t{home.lon_deg:.7f}\t0.0\t1"]
    for i, (east, north) in enumerate(points_enu, start=1):
        lines.append(f"{i}\t0\t{FRAME_LOCAL_NED}\t16\t0\t0\t0\t0\t{north:.4f}\t{east:.4f}\t0.0\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_global_wpl(path: Path, home: GeoPoint, points: Sequence[GeoPoint]) -> Path:
    """QGC WPL: item 0 home, then GLOBAL_RELATIVE_ALT waypoints."""
    lines = ["QGC WPL 110",
             f"0\t1\t0\t16\t0\t0\t0\t0\t{home.lat_deg:.7f}\t{home.lon_deg:.7f}\t0.0\t1"]
    for i, p in enumerate(points, start=1):
        lines.append(f"{i}\t0\t{FRAME_GLOBAL_RELATIVE_ALT}\t16\t0\t0\t0\t0\t"
                     f"{p.lat_deg:.7f}\t{p.lon_deg:.7f}\t0.0\t1")
    path.write_text("\n".join(lines) + "\n")
    return path
