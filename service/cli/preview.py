"""``neurotrack plot MISSION_FILE``: the path the daemon will drive, before it drives it.

A mission file (``.waypoints``, ``.plan``, ``.yaml``, ``.csv``) is read and checked
exactly as ``neurotrack upload`` does, converted as the daemon's mission server
converts it (global waypoints around the file's home, which stands in for the
vehicle's EKF origin), and turned into a path by the daemon's own reference step
(:class:`~neurotrack.service.control.reference.MissionReference` with the config's
``path`` limits): the rounded corners, the speed profile with its slow-downs and the
stop at the end are what the rover will be asked to follow. The rover starts, as in
the daemon, where it stands: ``--start X,Y[,THETA]`` (default: the origin, facing
the first waypoint).

Prints one line per waypoint (where the path passes it, how fast, when) and draws a
PNG next to the file (``-o`` for another name): A the path coloured by speed over the
straight legs between waypoints, B the speed along the path. Exit status: 0 drawn,
2 a bad file, config or start, or a mission the daemon could not drive (the reason
named), 3 without matplotlib (after the table).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from neurotrack.geometry import Pose
from neurotrack.reverse_start import ReverseArc
from neurotrack.waypoints import WaypointPath

from ..config import Config, load_config
from ..control.compose import path_limits_of
from ..control.reference import MissionReference
from ..errors import ConfigError
from ..mission.files import READ_FORMATS, WaypointFile, WaypointFileError, read_mission_file
from ..mission.model import Mission, MissionRejectedError, build_mission
from ..transports.base import GlobalOrigin

EXIT_OK, EXIT_BAD_INPUT, EXIT_NO_MATPLOTLIB = 0, 2, 3
SAMPLE_STEP_M = 0.05  # arc length between drawn points [m]
MAX_SAMPLES = 20_000  # a very long path is drawn with fewer points, not more memory


class PreviewError(ValueError):
    """The mission cannot be previewed (and the daemon could not drive it)."""


@dataclass(frozen=True, slots=True)
class Preview:
    """A mission and the path the daemon would build for it.

    Attributes:
        file: the mission file as read.
        mission: the mission as the daemon holds it (waypoints in ENU).
        start: the rover's pose the path starts from.
        path: the path (the rover's position first, then the waypoints still ahead).
        seqs: the mission seq of each waypoint on the path, in order.
        first: mission index of the first waypoint on the path (None: the mission's
            start); the ones before it the rover stands on (reached, not driven to).
        backing: the arc a car backs up along first (``path.reverse_start``: its first
            waypoint is behind it), or None; ``path`` then starts where it ends.
    """

    file: WaypointFile
    mission: Mission
    start: Pose
    path: WaypointPath
    seqs: tuple[int, ...]
    first: int | None = None
    backing: ReverseArc | None = None

    @property
    def waypoints_enu(self) -> tuple[tuple[float, float], ...]:
        """The waypoints driven, in order [m, ENU]."""
        first = self.mission.start_index if self.first is None else self.first
        return self.mission.waypoints_enu[first:]

    @property
    def first_point(self) -> int:
        """Index of the first waypoint among the path's points: 1 after the rover's
        start, 2 after a point where it rejoins a leg (after backing up)."""
        return len(self.path.waypoint_s) - len(self.seqs)

    @property
    def reached_at_start(self) -> tuple[int, ...]:
        """Seqs of the waypoints the rover stands on at the start (not driven to)."""
        first = self.mission.start_index if self.first is None else self.first
        return self.mission.waypoint_seqs[self.mission.start_index:first]


def _origin(file: WaypointFile) -> GlobalOrigin | None:
    """The file's home as the origin global waypoints are converted around."""
    first = file.items[0] if file.items else None
    if first is None or not first.is_global:
        return None
    return GlobalOrigin(first.x, first.y, first.z, 0.0)


def _facing_first(mission: Mission, x: float, y: float) -> Pose:
    """At (x, y), facing the first waypoint that is not there."""
    for wx, wy in mission.active_waypoints_enu:
        if math.hypot(wx - x, wy - y) > 0.01:
            return Pose(x, y, math.atan2(wy - y, wx - x))
    return Pose(x, y, 0.0)


def build_preview(file: WaypointFile, config: Config, start: Pose | None = None) -> Preview:
    """The path the daemon would build for ``file`` with ``config`` from ``start``.

    ``start`` None is the origin; a NaN heading faces the first waypoint.

    Raises:
        PreviewError: the daemon would refuse the mission, or could not build its path.
    """
    try:
        mission = build_mission(file.items, _origin(file), 1e4)
    except MissionRejectedError as exc:
        raise PreviewError(f"{file.source}: the daemon would refuse it: {exc}") from exc
    pose = start if start is not None else Pose(0.0, 0.0, math.nan)
    if math.isnan(pose.theta):
        pose = _facing_first(mission, pose.x, pose.y)
    reference = MissionReference(path_limits_of(config), config.path.max_lead_m,
                                 reverse_start=config.path.reverse_start)
    reference.steering = None if config.limits.steering == "auto" else config.limits.steering
    # As the daemon loads a mission (Daemon._load): its holds, acceptance radii and leg
    # speeds shape the path, and its seqs name the items in a path error.
    if not reference.set_mission(mission.waypoints_enu, mission.start_index, keep_driving=False,
                                 options=mission.waypoint_options,
                                 seqs=mission.waypoint_seqs):
        raise PreviewError(f"{file.source}: no waypoint to drive")
    failure = reference.begin(pose, resume=False)
    backing = reference.backing_arc
    if backing is not None:  # as the ticks drive it: to its end, then the path from rest
        end = backing.end_pose
        while reference.advance(0.02, end) is not None:
            pass
        failure = reference.take_over(end, 0.0)
        pose = end
    governor = reference.governor
    if failure is not None or governor is None:
        raise PreviewError(f"{file.source}: the daemon could not drive it: "
                           f"{file.in_file_terms(str(failure))}")
    first = reference.start_index if backing is not None else reference.waypoint_index
    assert first is not None  # there is a path
    return Preview(file, mission, pose, governor.path, mission.waypoint_seqs[first:], first,
                   backing)


def table(preview: Preview) -> str:
    """One line per waypoint: where the path passes it, its speed, time and hold there.

    A time counts the holds at the waypoints before it (the rover waits there), not
    its own; the header's duration counts them all.
    """
    path = preview.path
    start = preview.start
    first = preview.first_point
    holds = path.waypoint_hold_s[first:]  # [0] is the rover's start
    max_speed = max([path.limits.cruise_speed_mps, *(
        o.speed_mps for o in preview.mission.waypoint_options if o.speed_mps is not None)])
    lines = [
        f"{preview.file.source}: {len(preview.seqs)} waypoint"
        f"{'' if len(preview.seqs) == 1 else 's'} from ({start.x:.2f}, {start.y:.2f}) heading "
        f"{math.degrees(start.theta):.0f} deg: path {path.length_m:.1f} m, "
        f"{path.duration_s + sum(holds):.1f} s, at most {max_speed:g} m/s",
        f"  {'item':>4}  {'x [m]':>8}  {'y [m]':>8}  {'s [m]':>7}  {'speed [m/s]':>11}  "
        f"{'time [s]':>8}  {'hold [s]':>8}",
    ]
    reached = preview.reached_at_start
    if preview.backing is not None:
        arc = preview.backing
        lines.insert(1, f"  (backs up {arc.length_m:.2f} m first, along a "
                        f"{1.0 / abs(arc.curvature):.1f} m arc from ({arc.x0:.2f}, {arc.y0:.2f}),"
                        " its first waypoint behind it: path.reverse_start)")
    if reached:
        lines.insert(1, f"  (item{'s' if len(reached) > 1 else ''} "
                        f"{', '.join(map(str, reached))} under the rover at the start: reached, "
                        "not driven to)")
    passes = path.waypoint_s[first:]
    held = 0.0
    for seq, (x, y), s, hold in zip(preview.seqs, preview.waypoints_enu, passes, holds,
                                    strict=True):
        lines.append(f"  {seq:>4}  {x:>8.2f}  {y:>8.2f}  {s:>7.2f}  {path.speed_at_s(s):>11.2f}  "
                     f"{path.time_at_s(s) + held:>8.1f}  {hold:>8.1f}")
        held += hold
    return "\n".join(lines)


def _samples(path: WaypointPath) -> tuple[list[float], list[float], list[float], list[float]]:
    """(s, x, y, v) along the path, every SAMPLE_STEP_M (or fewer for a long path)."""
    count = min(max(int(path.length_m / SAMPLE_STEP_M), 2), MAX_SAMPLES)
    s = [path.length_m * k / (count - 1) for k in range(count)]
    xy = [path.geometry_at_s(si)[:2] for si in s]
    return s, [p[0] for p in xy], [p[1] for p in xy], [path.speed_at_s(si) for si in s]


def _labels(preview: Preview) -> dict[tuple[float, float], str]:
    """Waypoint -> its seq(s): a square's start and end share one label, "0, 4"."""
    labels: dict[tuple[float, float], list[str]] = {}
    for seq, (x, y) in zip(preview.seqs, preview.waypoints_enu, strict=True):
        near = next((p for p in labels if math.hypot(p[0] - x, p[1] - y) < 0.05), (x, y))
        labels.setdefault(near, []).append(str(seq))
    return {point: ", ".join(seqs) for point, seqs in labels.items()}


def figure(preview: Preview) -> Any:
    """A and B panels (see the module docstring) as a matplotlib Figure.

    Raises:
        ImportError: matplotlib is missing.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    s, x, y, v = _samples(preview.path)
    fig = Figure(figsize=(8.0, 9.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, height_ratios=[2.2, 1.0])
    legs = [(preview.start.x, preview.start.y), *preview.waypoints_enu]
    top.plot([p[0] for p in legs], [p[1] for p in legs], "--", color="0.6", lw=1,
             label="straight legs")
    segments = [[(x[k], y[k]), (x[k + 1], y[k + 1])] for k in range(len(x) - 1)]
    lines = LineCollection(segments, array=v[:-1], cmap="viridis", linewidths=2.5)
    top.add_collection(lines)
    fig.colorbar(lines, ax=top, label="path speed [m/s]")
    for (wx, wy), label in _labels(preview).items():
        top.plot(wx, wy, "o", color="tab:red", ms=5)
        top.annotate(label, (wx, wy), textcoords="offset points", xytext=(5, 5))
    if preview.backing is not None:
        arc = preview.backing
        back = [arc.point_at(arc.length_m * k / 40) for k in range(41)]
        top.plot([p[0] for p in back], [p[1] for p in back], ":", color="tab:orange", lw=2.5,
                 label="backing up first (path.reverse_start)")
    top.plot(preview.start.x, preview.start.y, ">", color="black", ms=9, label="rover start")
    top.set_aspect("equal", adjustable="datalim")
    top.autoscale_view()
    top.set(xlabel="x east [m]", ylabel="y north [m]",
            title=f"A  path the daemon will drive: {preview.path.length_m:.1f} m, "
                  f"{preview.path.duration_s + sum(preview.path.waypoint_hold_s):.1f} s")
    top.legend(loc="best")
    top.grid(True, alpha=0.3)
    bottom.plot(s, v, color="tab:blue")
    first = preview.first_point
    for seq, ws, hold in zip(preview.seqs, preview.path.waypoint_s[first:],
                             preview.path.waypoint_hold_s[first:], strict=True):
        bottom.axvline(ws, color="tab:red", lw=0.8, ls=":")
        label = f"{seq}, hold {hold:g} s" if hold > 0.0 else str(seq)
        bottom.annotate(label, (ws, 0.0), textcoords="offset points", xytext=(3, 3))
    bottom.axhline(preview.path.limits.cruise_speed_mps, color="0.6", ls="--", lw=1,
                   label="path.cruise_speed_mps")
    bottom.set(xlabel="distance along the path s [m]", ylabel="speed [m/s]",
               title="B  speed profile (corners slowed, stops at holds and at the end)")
    bottom.legend(loc="center")
    bottom.grid(True, alpha=0.3)
    return fig


def _start(text: str) -> Pose:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"want X,Y or X,Y,THETA, got {text!r}") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"want X,Y or X,Y,THETA (finite numbers), got {text!r}")
    return Pose(values[0], values[1], values[2] if len(values) == 3 else math.nan)


def _parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Preview the path the daemon will drive for a mission file: rounded "
                    "corners and speed profile, built by the daemon's own code. (Given a "
                    "daemon run log or a simulator log, plot draws the run instead.)")
    parser.add_argument("missions", nargs="+", type=Path, metavar="MISSION_FILE",
                        help="a .waypoints, .plan, .yaml or .csv mission file")
    parser.add_argument("-o", "--output", type=Path, metavar="PNG",
                        help="the figure's file (one MISSION_FILE only; default: next to it)")
    parser.add_argument("--config", type=Path, metavar="PATH",
                        help="the daemon's config, for its path limits (default: built-in)")
    parser.add_argument("--start", type=_start, metavar="X,Y[,THETA]",
                        help="where the rover starts [m, m, rad ENU] (default: the origin, "
                             "facing the first waypoint)")
    parser.add_argument("--format", choices=READ_FORMATS, help="file format (default: by "
                        "extension)")
    return parser


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack plot MISSION_FILE``; returns the exit status."""
    args = _parser(command).parse_args(argv)
    # A path the reference step refuses is reported below, as this command's error; its
    # warning for the daemon's journal would only repeat it.
    logging.getLogger(MissionReference.__module__).addHandler(logging.NullHandler())
    logging.getLogger(MissionReference.__module__).propagate = False
    if args.output is not None and (len(args.missions) > 1 or args.output.suffix != ".png"):
        print(f"neurotrack {command}: -o takes one MISSION_FILE and a .png name", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    status = EXIT_OK
    for path in args.missions:
        try:
            preview = build_preview(read_mission_file(path, args.format), config, args.start)
        except (WaypointFileError, PreviewError) as exc:
            print(f"neurotrack {command}: {exc}", file=sys.stderr)
            status = EXIT_BAD_INPUT
            continue
        print(table(preview))
        try:
            fig = figure(preview)
        except ImportError:
            print(f"neurotrack {command}: drawing needs matplotlib, which is not installed: "
                  "pip install 'neurotrack[plot]'", file=sys.stderr)
            return EXIT_NO_MATPLOTLIB
        out = args.output or path.with_suffix(".png")
        fig.savefig(out, dpi=110)
        print(f"wrote {out}")
    return status
