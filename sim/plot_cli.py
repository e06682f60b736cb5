"""``neurotrack plot LOG [-o PNG]``: figures from a daemon run log or a simulator log.

The kind of log is told from its header row (see :mod:`.logfiles`); anything else is
refused with a message naming the file and what was expected. matplotlib is an
optional dependency (``pip install 'neurotrack[plot]'``) imported only here, when a
figure is drawn; without it the command says so and exits 3.

A run log is drawn in the layout of the paper's figures by :mod:`.figures` (the code
that draws ``neurotrack paper``'s runs): A path against reference, B v and w
commands, C the tracking errors of eq 3, D orientation. A ground-truth log gets the
true path and the true and commanded v and w. :func:`demo_figure` (used by
``neurotrack demo``) overlays the ground truth on the daemon's reference.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from neurotrack.closedloop import Trajectory

from .figures import FiguresUnavailableError, tracking_figure
from .logfiles import FloatArray, LogFormatError, LogTable, read_log

EXIT_BAD_INPUT = 2
EXIT_NO_MATPLOTLIB = 3


class PlotUnavailableError(RuntimeError):
    """matplotlib is not installed."""


def new_figure(rows: int, height_in: float) -> Any:
    """A matplotlib Figure (no pyplot, no display needed) with ``rows`` stacked axes slots.

    Raises:
        PlotUnavailableError: matplotlib is missing.
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotUnavailableError(
            "plotting needs matplotlib, which is not installed: "
            "pip install 'neurotrack[plot]' (or pip install matplotlib)"
        ) from exc
    return Figure(figsize=(8.0, height_in), layout="constrained")


def _path_axes(fig: Any, spec: Any) -> Any:
    ax = fig.add_subplot(spec)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.grid(True, alpha=0.3)
    return ax


def _time_axes(fig: Any, spec: Any, ylabel: str, sharex: Any = None) -> Any:
    ax = fig.add_subplot(spec, sharex=sharex)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return ax


def _finite(*cols: FloatArray) -> npt.NDArray[np.bool_]:
    """Mask of rows where every given column is finite."""
    mask = np.ones(len(cols[0]), dtype=bool)
    for col in cols:
        mask &= np.isfinite(col)
    return mask


def groundtruth_figure(log: LogTable) -> Any:
    """Path, v and w against time from a simulator ground-truth log."""
    fig = new_figure(3, 9.0)
    grid = fig.add_gridspec(3, 1, height_ratios=(2.2, 1, 1))
    t, x, y = log.col("t"), log.col("x"), log.col("y")
    ax = _path_axes(fig, grid[0])
    ax.plot(x, y, label="true path")
    ax.plot(x[:1], y[:1], "o", color="green", label="start")
    ax.plot(x[-1:], y[-1:], "s", color="red", label="end")
    ax.legend(loc="best")
    ax.set_title(f"simulator ground truth: {log.path.name}")
    _velocity_panels(fig, grid, t, log)
    return fig


def _velocity_panels(fig: Any, grid: Any, t: FloatArray, log: LogTable) -> None:
    """v and w against time: the true rover's and the commanded (ground-truth log)."""
    av = _time_axes(fig, grid[1], "v [m/s]")
    av.plot(t, log.col("v"), label="v (true)")
    av.plot(t, log.col("v_cmd"), "--", label="v_cmd")
    av.legend(loc="best")
    aw = _time_axes(fig, grid[2], "w [rad/s]", sharex=av)
    aw.plot(t, log.col("w"), label="w (true)")
    aw.plot(t, log.col("w_cmd"), "--", label="w_cmd")
    aw.set_xlabel("t [s] (simulated)")
    aw.legend(loc="best")


def runlog_trajectory(log: LogTable) -> Trajectory:
    """The run log's ticks that have a pose and a reference, as a closed-loop Trajectory.

    So a daemon run is drawn by the same code as the paper's runs
    (:func:`.figures.tracking_figure`). Time starts at the first such tick; the run log
    has no measured velocity, so ``velocity`` holds the commands.

    Raises:
        LogFormatError: no tick has both (the daemon never tracked a mission).
    """
    cols = ("pose_x", "pose_y", "pose_theta", "ref_x", "ref_y", "ref_theta", "ref_v", "ref_w")
    rows = _finite(*(log.col(c) for c in cols))
    if not rows.any():
        raise LogFormatError(
            f"{log.path}: no control tick with both a pose and a reference (the daemon "
            "never tracked a mission in this run): nothing to plot"
        )

    def stack(*names: str) -> FloatArray:
        return np.column_stack([log.col(n)[rows] for n in names])

    t = log.col("t")[rows]
    command = np.nan_to_num(stack("v_cmd", "w_cmd"))
    dt = np.diff(t)
    return Trajectory(
        tracker="daemon", dt_s=float(np.median(dt)) if dt.size else 0.0, t=t - t[0],
        pose=stack("pose_x", "pose_y", "pose_theta"), velocity=command,
        desired=stack("ref_x", "ref_y", "ref_theta", "ref_v", "ref_w"), command=command,
        error=stack("e_d", "e_l", "e_theta"), cross_track_m=log.col("cross_track_m")[rows],
    )


def demo_figure(truth: LogTable, run: LogTable, waypoints_xy: Sequence[tuple[float, float]]) -> Any:
    """The demo's figure: true path against the daemon's reference and the waypoints,
    then the true and commanded v and w against (simulated) time."""
    fig = new_figure(3, 9.5)
    grid = fig.add_gridspec(3, 1, height_ratios=(2.4, 1, 1))
    ax = _path_axes(fig, grid[0])
    ref = _finite(run.col("ref_x"), run.col("ref_y"))
    ax.plot(run.col("ref_x")[ref], run.col("ref_y")[ref], "--", color="gray", label="reference")
    ax.plot(truth.col("x"), truth.col("y"), label="rover (ground truth)")
    wx = [p[0] for p in waypoints_xy]
    wy = [p[1] for p in waypoints_xy]
    ax.plot(wx, wy, "x", color="black", markersize=9, label="waypoints")
    for i, (px, py) in enumerate(waypoints_xy):
        ax.annotate(str(i + 1), (px, py), textcoords="offset points", xytext=(5, 5))
    ax.legend(loc="best")
    ax.set_title("neurotrack demo: path against reference")
    _velocity_panels(fig, grid, truth.col("t"), truth)
    return fig


def save(fig: Any, out: Path) -> Path:
    """Write a figure as PNG (creating the folder) and return the path."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out


def _parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Draw a figure from a daemon run log (<state-dir>/runs/run-*.csv, or "
        "run-*.csv.gz for the older, compressed ones) or a "
        "simulator ground-truth log (neurotrack sim --log); the kind is told by its header. "
        "Each LOG gets its own PNG (next to it, unless -o names one for a single LOG).",
    )
    parser.add_argument("logs", type=Path, nargs="+", metavar="LOG", help="CSV log(s) to plot")
    parser.add_argument(
        "-o", "--output", type=Path, default=None, metavar="PNG",
        help="PNG to write, for a single LOG (default: the log's path with .png)",
    )
    return parser


def plot_log(path: Path, out: Path) -> str:
    """Draw one log to ``out``; returns a one-line summary.

    Raises:
        LogFormatError: the file is not a usable log.
        PlotUnavailableError: matplotlib is missing.
    """
    log = read_log(path)
    if log.rows == 0:
        raise LogFormatError(f"{path}: {log.description} has a header but no rows")
    if log.kind == "runlog":
        try:
            tracking_figure(runlog_trajectory(log), f"daemon run log: {path.name}", out,
                            heading="unwrapped")
        except FiguresUnavailableError as exc:
            raise PlotUnavailableError(str(exc)) from exc
    else:
        save(groundtruth_figure(log), out)
    return f"{log.description}, {log.rows} rows -> {out}"


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack plot``; returns the exit status.

    Every log is tried (a bad one does not stop the others); the status is 0 if all
    were drawn, 2 if any was not a usable log, 3 if matplotlib is missing.
    """
    args = _parser(command).parse_args(argv)
    if args.output is not None and len(args.logs) > 1:
        print(f"neurotrack {command}: -o/--output takes a single LOG, got {len(args.logs)}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.output is not None and args.output.suffix.lower() != ".png":
        print(f"neurotrack {command}: --output {args.output}: must end in .png", file=sys.stderr)
        return EXIT_BAD_INPUT
    status = 0
    for path in args.logs:
        try:
            default = (path.with_suffix("") if path.suffix == ".gz" else path).with_suffix(".png")
            print(plot_log(path, args.output or default))
        except LogFormatError as exc:
            print(f"neurotrack {command}: {exc}", file=sys.stderr)
            status = EXIT_BAD_INPUT
        except PlotUnavailableError as exc:
            print(f"neurotrack {command}: {exc}", file=sys.stderr)
            return EXIT_NO_MATPLOTLIB
    return status
