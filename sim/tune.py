"""``neurotrack tune``: sweep tracker gains for a rover with the batch simulator.

Given the rover's limits (speed, accelerations, yaw rate, actuator lag) and its pose
source (noise, rate), it draws gain sets for each tracker kind, drives the batch
simulator (``neurotrack.batch``) from several starts on several missions
(:mod:`.tune_missions`), scores every set (``neurotrack.tuning``: the objective is
there and in docs/CLI.md), prints a table of each kind's best set, prints the best
one as the daemon config's ``controller:`` section, and writes the trade-off plot
(mean settle time against max |dv/dt| and max |dw/dt|, every set of every kind).
Progress goes to stderr, at most twice a second.

Exit status: 0 done (also when no set met the constraints: the table says so), 2 bad
arguments, 1 output that could not be written, 3 a plot asked for without matplotlib.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import numpy as np

from neurotrack.batch import BatchKind, PoseSensor
from neurotrack.rover import RoverLimits, RoverParams
from neurotrack.tuning import (
    OBJECTIVES,
    TUNE_KINDS,
    TuneResult,
    TuneSetup,
    best_index,
    evaluate,
    merge,
    ranking,
    refine_gains,
    sample_gains,
    start_poses,
    total_steps,
)

from .tune_missions import MISSIONS, build_missions

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_NO_MATPLOTLIB = 0, 1, 2, 3
DEFAULT_PLOT = Path("tune_tradeoff.png")


class BadInputError(ValueError):
    """An argument combination that cannot be tuned for; the message says why."""


def _parser(command: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Sweep tracker gains on the batch simulator for a rover's limits; print "
                    "the best as the daemon's controller: section and plot the trade-off.")
    rover = p.add_argument_group("rover (defaults: deploy/neurotrack.yaml's limits)")
    rover.add_argument("--max-speed", type=float, default=1.0, metavar="MPS",
                       help="speed limit |v| [m/s] (default 1.0)")
    rover.add_argument("--max-accel", type=float, default=1.0, metavar="MPS2",
                       help="acceleration limit |dv/dt| [m/s^2] (default 1.0)")
    rover.add_argument("--max-yaw-rate", type=float, default=1.5, metavar="RAD_S",
                       help="yaw-rate limit |w| [rad/s] (default 1.5)")
    rover.add_argument("--max-yaw-accel", type=float, default=3.0, metavar="RAD_S2",
                       help="yaw acceleration limit |dw/dt| [rad/s^2] (default 3.0)")
    rover.add_argument("--lag-k", type=float, default=5.0, metavar="PER_S",
                       help="first-order actuator lag k [1/s] (eqs 20-21); 0 = none "
                            "(default 5, a 0.2 s time constant)")
    pose = p.add_argument_group("pose source and control loop")
    pose.add_argument("--pose-noise-m", type=float, default=0.0, metavar="M",
                      help="standard deviation of the pose noise on x and y [m] (default 0)")
    pose.add_argument("--pose-noise-deg", type=float, default=0.0, metavar="DEG",
                      help="standard deviation of the heading noise [deg] (default 0)")
    pose.add_argument("--pose-rate", type=float, default=50.0, metavar="HZ",
                      help="pose rate [Hz]; the last pose is held between (default 50)")
    pose.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                      help="control loop rate [Hz] (default 50, the daemon's loop.rate_hz)")
    sweep = p.add_argument_group("sweep")
    sweep.add_argument("--kinds", default=",".join(TUNE_KINDS), metavar="K1,K2",
                       help=f"tracker kinds to tune (default {','.join(TUNE_KINDS)})")
    sweep.add_argument("--missions", default="line,circle,square", metavar="M1,M2",
                       help=f"missions, from {', '.join(MISSIONS)} (default line,circle,square)")
    sweep.add_argument("--speed", type=float, default=0.8, metavar="MPS",
                       help="cruise speed of the missions [m/s] (default 0.8, the daemon's "
                            "path.cruise_speed_mps)")
    sweep.add_argument("--path-start-tau", type=float, default=0.5, metavar="S",
                       help="the square's start-up ramp, path.start_tau_s [s] (default 0.5)")
    sweep.add_argument("--samples", type=int, default=150, metavar="N",
                       help="gain sets per kind and round; round 1 draws them from the gain "
                            "ranges (the kind's defaults first) (default 150)")
    sweep.add_argument("--rounds", type=int, default=2, metavar="R",
                       help="search rounds; rounds 2.. draw around the best 10 so far "
                            "(default 2)")
    sweep.add_argument("--objective", choices=OBJECTIVES, default="rms",
                       help="what 'best' minimises among the sets within the rover's limits: "
                            "rms = mean RMS position error, settle = mean settle time "
                            "(default rms; see docs/CLI.md)")
    sweep.add_argument("--starts", type=int, default=4, metavar="N",
                       help="start poses per mission, the nominal one first (default 4)")
    sweep.add_argument("--start-offset", type=float, default=1.0, metavar="M",
                       help="starts are offset up to +-M in x and y [m] (default 1.0)")
    sweep.add_argument("--start-heading", type=float, default=45.0, metavar="DEG",
                       help="and up to +-DEG in heading [deg] (default 45)")
    sweep.add_argument("--band", type=float, default=0.05, metavar="M",
                       help="settled = position error below M to the end of the run [m] "
                            "(default 0.05, as docs/PAPER.md)")
    sweep.add_argument("--seed", type=int, default=1, help="seed of gains, starts, noise")
    out = p.add_argument_group("output")
    out.add_argument("--plot", type=Path, default=DEFAULT_PLOT, metavar="PNG",
                     help=f"trade-off plot to write (default {DEFAULT_PLOT})")
    out.add_argument("--no-plot", action="store_true", help="skip the plot (no matplotlib)")
    out.add_argument("--json", type=Path, metavar="PATH", help="write every scored set as JSON")
    return p


def _kinds(text: str) -> list[BatchKind]:
    names = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in names if k not in TUNE_KINDS]
    if bad or not names:
        raise BadInputError(f"--kinds: unknown kind(s) {', '.join(bad) or '(none)'}; "
                       f"valid: {', '.join(TUNE_KINDS)} (pure_pursuit has no batch kernel)")
    return [next(k for k in TUNE_KINDS if k == name) for name in dict.fromkeys(names)]


def _check_args(a: argparse.Namespace) -> None:
    positive = {"--max-speed": a.max_speed, "--max-accel": a.max_accel,
                "--max-yaw-rate": a.max_yaw_rate, "--max-yaw-accel": a.max_yaw_accel,
                "--pose-rate": a.pose_rate, "--rate": a.rate, "--speed": a.speed,
                "--band": a.band}
    at_least_zero = {"--lag-k": a.lag_k, "--pose-noise-m": a.pose_noise_m,
                     "--pose-noise-deg": a.pose_noise_deg, "--path-start-tau": a.path_start_tau,
                     "--start-offset": a.start_offset, "--start-heading": a.start_heading}
    for flag, value in positive.items():
        if not (math.isfinite(value) and value > 0.0):
            raise BadInputError(f"{flag} must be a finite number > 0, got {value:g}")
    for flag, value in at_least_zero.items():
        if not (math.isfinite(value) and value >= 0.0):
            raise BadInputError(f"{flag} must be a finite number >= 0, got {value:g}")
    for flag, count in (("--samples", a.samples), ("--starts", a.starts),
                        ("--rounds", a.rounds)):
        if count < 1:
            raise BadInputError(f"{flag} must be >= 1, got {count}")
    if a.speed > a.max_speed:
        raise BadInputError(f"--speed {a.speed:g} m/s is above the rover's --max-speed "
                       f"{a.max_speed:g} m/s")


def _setup(a: argparse.Namespace) -> TuneSetup:
    limits = RoverLimits(a.max_speed, a.max_accel, a.max_yaw_rate, a.max_yaw_accel)
    rover = RoverParams(lag_k=a.lag_k or None, limits=limits)
    try:
        missions = build_missions([m.strip() for m in a.missions.split(",") if m.strip()],
                                  a.speed, limits, a.path_start_tau)
    except ValueError as exc:
        raise BadInputError(f"--missions: {exc}") from exc
    if not missions:
        raise BadInputError("--missions: give at least one mission")
    sensor = PoseSensor(a.pose_noise_m, math.radians(a.pose_noise_deg), a.pose_rate, a.seed)
    rng = np.random.default_rng(a.seed)
    starts = tuple(start_poses(m.start, a.starts, a.start_offset, math.radians(a.start_heading),
                               rng) for m in missions)
    return TuneSetup(rover, sensor, 1.0 / a.rate, missions, starts, a.band)


class Progress:
    """Progress on stderr: on a terminal one line rewritten at most every 0.5 s, else a
    line at most every 5 s (logs stay short); always the 100 % line of each kind."""

    def __init__(self, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty()
        self.every_s = 0.5 if self.tty else 5.0
        self.clock = clock
        self.last, self.label = -math.inf, ""

    def start(self, label: str) -> None:
        """A new kind: show its first line at once."""
        self.label, self.last = label, -math.inf

    def __call__(self, done: int, total: int) -> None:
        now = self.clock()
        finished = done >= total
        if now - self.last < self.every_s and not finished:
            return
        self.last = now
        text = (f"tune: {self.label} {100.0 * done / total:5.1f} % "
                f"({done / 1e6:.1f} of {total / 1e6:.1f} M robot-steps)")
        end = "\n" if finished or not self.tty else ""
        print(("\r" if self.tty else "") + text, end=end, file=self.stream, flush=True)


def _turn_bound_max(rover: RoverParams) -> float:
    """Largest b_w tried [rad/s]: the rover's yaw-rate limit (a bound far above what the
    rover can turn only winds the turn neuron up; docs/PAPER.md)."""
    limit = rover.limits.max_yaw_rate_rad_s
    return limit if math.isfinite(limit) else math.inf


def _tune(kinds: list[BatchKind], a: argparse.Namespace,
          setup: TuneSetup) -> dict[str, TuneResult]:
    progress, results = Progress(), dict[str, TuneResult]()
    headroom = _turn_bound_max(setup.rover)
    runs = sum(map(len, setup.starts))
    for kind in kinds:
        rng = np.random.default_rng(a.seed)
        try:
            gains = sample_gains(kind, a.samples, rng, headroom)
        except ValueError as exc:
            raise BadInputError(str(exc)) from exc
        scores = None
        for r in range(a.rounds):
            progress.start(f"{kind} round {r + 1}/{a.rounds} ({a.samples} sets x {runs} runs)")
            new = evaluate(kind, gains, setup, progress)
            scores = new if scores is None else merge(scores, new)
            order = ranking(scores, setup.rover, a.objective)
            gains = refine_gains(kind, scores, order, a.samples, rng, headroom)
        assert scores is not None
        results[kind] = best_index(scores, setup.rover, a.objective)
    return results


def _fmt(x: float, digits: int = 2) -> str:
    return "never" if not math.isfinite(x) else f"{x:.{digits}f}"


def table(results: dict[str, TuneResult]) -> str:
    """One row per kind: its best set, settle, rates, feasibility."""
    rows = ["| kind | feasible sets | best: mean RMS [m] | mean settle [s] | "
            "max\\|dv/dt\\| [m/s^2] | max\\|dw/dt\\| [rad/s^2] | meets limits | gains |",
            "|---|---:|---:|---:|---:|---:|---|---|"]
    for kind, r in results.items():
        s, i = r.scores, r.best
        gains = " ".join(f"{k}={v:g}" for k, v in s.gains_of(i).items() if k != "d")
        rows.append(f"| {kind} | {int(np.sum(s.feasible))}/{s.n} | {s.rms_m[i]:.3f} | "
                    f"{_fmt(s.settle_s[i])} | {s.max_dv_dt[i]:.2f} | {s.max_dw_dt[i]:.2f} | "
                    f"{'yes' if r.feasible else 'NO'} | {gains} |")
    return "\n".join(rows)


def overall_best(results: dict[str, TuneResult], objective: str) -> str:
    """The kind whose best set wins: feasible first, then by the objective."""
    def key(kind: str) -> tuple[int, float, float]:
        r = results[kind]
        settle = float(r.scores.settle_s[r.best])
        settle = settle if math.isfinite(settle) else math.inf
        rms = float(r.scores.rms_m[r.best])
        return (0 if r.feasible else 1, *((rms, settle) if objective == "rms" else (settle, rms)))
    return min(results, key=key)


def config_snippet(kind: str, result: TuneResult, a: argparse.Namespace) -> str:
    """The daemon config's controller: section for this set (and the limits it assumed)."""
    gains = result.scores.gains_of(result.best)
    lines = [f"# neurotrack tune: best of {', '.join(a.kinds.split(','))} for this rover"
             f"{'' if result.feasible else ' (NOT within its limits: see the table)'}",
             "controller:", f"  type: {kind}"]
    lines += [f"  {name}: {value:g}" for name, value in gains.items()]
    lines += ["# tuned for limits: max_speed_mps "
              f"{a.max_speed:g}, max_accel_mps2 {a.max_accel:g}, max_yaw_rate_rad_s "
              f"{a.max_yaw_rate:g}, max_yaw_accel_rad_s2 {a.max_yaw_accel:g}; path "
              f"cruise {a.speed:g} m/s; loop {a.rate:g} Hz, pose {a.pose_rate:g} Hz"]
    return "\n".join(lines)


def _json(results: dict[str, TuneResult]) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for kind, r in results.items():
        s = r.scores
        for i in range(s.n):
            out.append({"kind": kind, "best": i == r.best, "feasible": bool(s.feasible[i]),
                        "gains": s.gains_of(i), "settle_s": _num(s.settle_s[i]),
                        "unsettled_runs": int(s.unsettled[i]),
                        "max_dv_dt": float(s.max_dv_dt[i]), "max_dw_dt": float(s.max_dw_dt[i]),
                        "max_w": float(s.max_w[i]), "rms_m": float(s.rms_m[i])})
    return out


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _write(a: argparse.Namespace, results: dict[str, TuneResult], setup: TuneSetup,
           command: str) -> int:
    if a.json is not None:
        a.json.write_text(json.dumps(_json(results), indent=1) + "\n")
    if a.no_plot:
        return EXIT_OK
    from .figures import FiguresUnavailableError, tradeoff_figure

    title = (f"{', '.join(m.name for m in setup.missions)}; lag k = {a.lag_k:g} 1/s, "
             f"|v| <= {a.max_speed:g}, |dv/dt| <= {a.max_accel:g}, |w| <= {a.max_yaw_rate:g}, "
             f"|dw/dt| <= {a.max_yaw_accel:g}; {a.rate:g} Hz")
    try:
        path = tradeoff_figure({k: (r.scores, r.best) for k, r in results.items()},
                               setup.rover.limits, title, a.plot)
    except FiguresUnavailableError as exc:
        print(f"neurotrack {command}: {exc} (or use --no-plot)", file=sys.stderr)
        return EXIT_NO_MATPLOTLIB
    print(f"\nplot: {path}")
    return EXIT_OK


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack tune``; returns the exit status."""
    try:
        a = _parser(command).parse_args(argv)
    except SystemExit as exc:
        return EXIT_OK if exc.code == 0 else EXIT_BAD_INPUT
    try:
        _check_args(a)
        kinds = _kinds(a.kinds)
        setup = _setup(a)
        results = _tune(kinds, a, setup)
    except BadInputError as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    steps = len(kinds) * a.rounds * total_steps(setup, a.samples)
    print(f"{len(kinds)} kinds x {a.rounds} rounds x {a.samples} gain sets x "
          f"{sum(map(len, setup.starts))} runs ({steps / 1e6:.1f} M robot-steps); "
          f"objective {a.objective}, settle band {a.band:g} m\n")
    print(table(results))
    best = overall_best(results, a.objective)
    print("\nPaste into the daemon config (deploy/neurotrack.yaml):\n")
    print(config_snippet(best, results[best], a))
    try:
        return _write(a, results, setup, command)
    except OSError as exc:
        print(f"neurotrack {command}: cannot write output: {exc}", file=sys.stderr)
        return EXIT_FAILED
