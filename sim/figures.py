"""Figures of closed-loop runs, in the layout of the paper's Figs 3 to 5.

matplotlib is optional (the ``plot`` extra). It is imported here, inside the
functions, on the Agg backend (no display; figures are built as
``matplotlib.figure.Figure`` objects, never through pyplot's global state), so
importing this module costs nothing and works without matplotlib.

Panels of :func:`tracking_figure` (one run):

* A: the desired path (solid) and the robot's path (dash-dot), start markers;
* B: the commanded v [m/s] and w [rad/s] over time;
* C: the tracking errors e_D, e_L [m] and e_theta [rad] of eq 3;
* D: the robot's orientation theta [rad]: in [0, 2 pi) when the run turns a full
  circle, as the paper plots it, else unwrapped; a run log (``heading="unwrapped"``)
  is always unwrapped, so a heading near 0 rad is a line, not bars between 0 and 2 pi.

Gaps in time (a run log's idle periods, rows that are missing: any step more than
``GAP_FACTOR`` times the usual one) break every line instead of joining its ends
with a straight segment that was never driven.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from neurotrack.closedloop import Trajectory
from neurotrack.rover import RoverLimits
from neurotrack.tuning import Scores, pareto_front

INSTALL_HINT = "install the 'plot' extra: pip install neurotrack[plot]"
GAP_FACTOR = 5.0  # a time step this many times the median one is a gap in the data


class FiguresUnavailableError(RuntimeError):
    """matplotlib is not installed."""


def _figure(width_in: float, height_in: float) -> Any:
    """A new Agg-backed Figure (no pyplot).

    Raises:
        FiguresUnavailableError: matplotlib is missing.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise FiguresUnavailableError(f"figures need matplotlib: {INSTALL_HINT}") from exc
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)  # the Agg canvas, whatever pyplot's backend may be
    return fig


def matplotlib_available() -> bool:
    """True if figures can be drawn here."""
    try:
        _figure(1.0, 1.0)
    except FiguresUnavailableError:
        return False
    return True


def _panel_path(ax: Any, run: Trajectory, label: str, style: str = "-.") -> None:
    ax.plot(run.pose[:, 0], run.pose[:, 1], style, lw=1.6, label=f"{label} robot")
    ax.plot(run.pose[0, 0], run.pose[0, 1], "o", ms=5, color=ax.lines[-1].get_color())


def _panel_reference(ax: Any, run: Trajectory) -> None:
    xy = run.desired[:, :2].copy()
    # Break the line where the desired point jumps (a step, not a path segment).
    step = np.hypot(*np.diff(xy, axis=0).T)
    usual = float(np.nanmedian(step)) if np.isfinite(step).any() else 0.0
    jumps = np.flatnonzero(step > 10.0 * usual + 1e-6)
    xy = np.insert(xy, jumps + 1, np.nan, axis=0)
    ax.plot(xy[:, 0], xy[:, 1], "-", color="0.2", lw=1.2, label="desired")
    ax.plot(run.desired[0, 0], run.desired[0, 1], "s", ms=5, color="0.2")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)


def _time_panel(ax: Any, letter: str, ylabel: str) -> None:
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.set_title(letter, loc="left", fontweight="bold")


def gap_rows(t: np.ndarray) -> np.ndarray:
    """Indices k where the step t[k] -> t[k + 1] is a gap (see the module docstring)."""
    dt = np.diff(t)
    if dt.size == 0:
        return np.empty(0, dtype=int)
    usual = float(np.median(dt))
    return np.flatnonzero(dt > max(GAP_FACTOR * usual, 1e-12))


def _break(gaps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` with a NaN row after each gap: matplotlib ends the line there."""
    return np.insert(np.asarray(values, dtype=float), gaps + 1, np.nan, axis=0)


def _broken(run: Trajectory) -> Trajectory:
    """The run with a NaN row at each gap in its time (for drawing only)."""
    gaps = gap_rows(run.t)
    if gaps.size == 0:
        return run
    return dataclasses.replace(
        run, t=_break(gaps, run.t), pose=_break(gaps, run.pose),
        velocity=_break(gaps, run.velocity), desired=_break(gaps, run.desired),
        command=_break(gaps, run.command), error=_break(gaps, run.error),
        cross_track_m=_break(gaps, run.cross_track_m))


def tracking_figure(run: Trajectory, title: str, path: Path, heading: str = "paper") -> Path:
    """Write the four-panel figure of one run to ``path`` (PNG); returns the path.

    ``heading``: "paper" draws panel D in [0, 2 pi) over full turns, as the paper does;
    "unwrapped" always draws it continuous (a run log).
    """
    return _save(tracking_plot(run, title, heading), path)


def tracking_plot(run: Trajectory, title: str, heading: str = "paper") -> Any:
    """The figure of :func:`tracking_figure`, as a matplotlib Figure (A, B, C, D axes)."""
    if heading not in ("paper", "unwrapped"):
        raise ValueError(f"heading must be 'paper' or 'unwrapped', got {heading!r}")
    sawtooth = heading == "paper" and (
        _spans_a_turn(run.pose[:, 2]) or _spans_a_turn(run.desired[:, 2]))
    gaps = gap_rows(run.t)  # headings are unwrapped whole, then broken like the rest
    theta_robot = _break(gaps, _orientation(run.pose[:, 2], sawtooth))
    theta_desired = _break(gaps, _orientation(run.desired[:, 2], sawtooth))
    run = _broken(run)
    fig = _figure(10.0, 7.5)
    axes = fig.subplots(2, 2)
    ax_a, ax_b, ax_c, ax_d = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]
    _panel_reference(ax_a, run)
    _panel_path(ax_a, run, run.tracker)
    ax_a.set_title("A", loc="left", fontweight="bold")
    ax_a.legend(loc="best", fontsize=8)
    ax_b.plot(run.t, run.command[:, 0], label="v command [m/s]")
    ax_b.plot(run.t, run.command[:, 1], "--", label="w command [rad/s]")
    ax_b.plot(run.t, run.desired[:, 3], ":", color="0.4", label="desired v [m/s]")
    _time_panel(ax_b, "B", "velocity")
    ax_b.legend(loc="best", fontsize=8)
    labels = ("e_D (longitudinal) [m]", "e_L (lateral) [m]", "e_theta (orientation) [rad]")
    for col, (label, style) in enumerate(zip(labels, ("-", "--", "-."), strict=True)):
        ax_c.plot(run.t, run.error[:, col], style, label=label)
    _time_panel(ax_c, "C", "tracking error")
    ax_c.legend(loc="best", fontsize=8)
    ax_d.plot(run.t, theta_robot, label="robot theta")
    ax_d.plot(run.t, theta_desired, ":", color="0.4", label="desired theta")
    _time_panel(ax_d, "D", "orientation [rad]" + (", in [0, 2 pi)" if sawtooth else ""))
    ax_d.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return fig


def comparison_figure(
    runs: Sequence[tuple[str, Trajectory]], title: str, path: Path
) -> Path:
    """Several runs on one reference: paths, v commands, cross-track and position error."""
    fig = _figure(11.0, 8.0)
    axes = fig.subplots(2, 2)
    ax_a, ax_b, ax_c, ax_d = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]
    _panel_reference(ax_a, runs[0][1])
    styles = ("-.", "--", ":", "-")
    for i, (label, run) in enumerate(runs):
        style = styles[i % len(styles)]
        _panel_path(ax_a, run, label, style)
        ax_b.plot(run.t, run.command[:, 0], style, label=label)
        ax_c.plot(run.t, run.cross_track_m, style, label=label)
        ax_d.plot(run.t, np.maximum(run.pos_error_m, 1e-6), style, label=label)
    ax_a.set_title("A  paths", loc="left", fontweight="bold")
    ax_a.legend(loc="best", fontsize=7)
    _time_panel(ax_b, "B  v command", "v [m/s]")
    _time_panel(ax_c, "C  distance from the path", "cross-track [m]")
    _time_panel(ax_d, "D  distance from the desired point", "|Pd - Pc| [m] (log)")
    ax_d.set_yscale("log")
    for ax in (ax_b, ax_c, ax_d):
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def tradeoff_figure(results: dict[str, tuple[Scores, int]], limits: RoverLimits, title: str,
                    path: Path) -> Path:
    """``neurotrack tune``'s plot: mean settle time against max |dv/dt| (A) and max
    |dw/dt| (B), one point per gain set, each kind's Pareto front as a line, its best
    set as a star, the rover's acceleration limits as dashed lines. Sets that leave a
    run unsettled are left out (counted in the legend)."""
    fig = _figure(12.0, 5.0)
    axes = fig.subplots(1, 2, sharey=True)
    panels = (("max_dv_dt", "max |dv/dt| of the command, from rest on [m/s²]",
               limits.max_accel_mps2),
              ("max_dw_dt", "max |dw/dt| of the command, from rest on [rad/s²]",
               limits.max_yaw_accel_rad_s2))
    for ax, (field, xlabel, limit) in zip(axes, panels, strict=True):
        for kind, (scores, best) in results.items():
            x, y = getattr(scores, field), scores.settle_s
            ok = np.isfinite(y)
            dots = ax.plot(x[ok], y[ok], ".", ms=4, alpha=0.35,
                           label=f"{kind} ({int(np.sum(~ok))} of {scores.n} never settle)")
            front = pareto_front(x, y)
            ax.plot(x[front], y[front], "-", lw=1.2, color=dots[0].get_color())
            if math.isfinite(y[best]):
                ax.plot(x[best], y[best], "*", ms=14, color=dots[0].get_color(),
                        markeredgecolor="black", label=f"{kind}: best")
        if math.isfinite(limit):
            ax.axvline(limit, ls="--", color="0.3", lw=1.0, label="rover limit")
        ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("mean settle time [s] (|Pd - Pc| < band to the end)")
    axes[0].set_title("A  settle time against velocity jumps", loc="left", fontweight="bold")
    axes[1].set_title("B  ... against turn-rate jumps", loc="left", fontweight="bold")
    axes[1].legend(loc="best", fontsize=7)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def _spans_a_turn(theta: np.ndarray) -> bool:
    unwrapped = np.unwrap(theta)
    return bool(np.ptp(unwrapped) > 2.0 * math.pi)


def _orientation(theta: np.ndarray, sawtooth: bool) -> np.ndarray:
    """Heading as the paper plots it: [0, 2 pi) over full turns, else continuous."""
    return np.mod(theta, 2.0 * math.pi) if sawtooth else np.unwrap(theta)


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
