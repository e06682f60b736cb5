"""Batch closed loop: robot-steps per second of the vectorised controller + rover model.

One robot-step = one controller step and one rover-model step for one robot (plus
the per-robot error/command statistics ``run_batch`` keeps). Measured in one run:

* ``run_batch`` at N = 100 000 robots (paper circle, dt = 0.01 s), neural,
  neural_bounded and backstepping, ideal actuators (the vectorised fast path), and the
  neural tracker with a lagging, acceleration-limited rover (the general Simpson path);
* the baseline: a naive Python loop over the scalar path (``Tracker.step`` +
  ``step_rover`` per robot per step) on N = 50 robots, whose per-robot-step rate is
  extrapolated to N = 100 000 (it is linear in N; running it at 100 000 would take
  minutes).

Prints a Markdown table: median robot-steps/s over repeats, and the ratio against the
naive loop. Target: >= 10 million robot-steps/s (neural, ideal).

Usage: python benchmarks/bench_batch.py [--robots 100000] [--seconds 1.0] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from neurotrack.batch import (
    BatchBacksteppingParams,
    BatchKind,
    BatchNeuralBoundedParams,
    BatchNeuralParams,
    BatchParams,
    run_batch,
)
from neurotrack.controllers import (
    BacksteppingParams,
    NeuralBoundedParams,
    NeuralParams,
    NeuralTracker,
)
from neurotrack.geometry import Pose
from neurotrack.reference import CircleReference
from neurotrack.rover import RoverLimits, RoverParams, RoverState, step_rover

TARGET = 10e6
DT = 0.01
PAPER_CIRCLE = NeuralParams(a=5.0, b=3.0, d=3.0, k2=2.0, k3=4.0, tau_s=0.05)
LAGGING = RoverParams(lag_k=5.0, limits=RoverLimits(max_speed_mps=2.0, max_accel_mps2=3.0))


def _starts(n: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    return np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n),
                            rng.uniform(-np.pi, np.pi, n)])


def _naive_rate(n: int, steps: int) -> float:
    """Robot-steps/s of a plain loop over the scalar tracker and plant."""
    ref = CircleReference((0.0, 0.0), 1.0, 1.0)
    rover = RoverParams()
    t0 = time.perf_counter()
    for x, y, th in _starts(n):
        tracker = NeuralTracker(PAPER_CIRCLE)
        s = RoverState(float(x), float(y), float(th))
        for k in range(steps + 1):
            cmd = tracker.step(Pose(s.x, s.y, s.theta), ref.sample(k * DT), DT)
            if k < steps:
                s = step_rover(rover, s, cmd, DT)
    return n * (steps + 1) / (time.perf_counter() - t0)


def _batch_rate(kind: BatchKind, n: int, seconds: float, rover: RoverParams) -> float:
    ref = CircleReference((0.0, 0.0), 1.0, 1.0)
    params: BatchParams = {
        "neural": lambda: BatchNeuralParams.of(PAPER_CIRCLE),
        "neural_bounded": lambda: BatchNeuralBoundedParams.of(
            NeuralBoundedParams(k2=2.0, k3=4.0, tau_s=0.05)),
        "backstepping": lambda: BatchBacksteppingParams.of(BacksteppingParams(tau_s=0.05)),
    }[kind]()
    starts = _starts(n)
    t0 = time.perf_counter()
    run_batch(kind, params, ref, rover, starts, DT, seconds)
    elapsed = time.perf_counter() - t0
    return n * (round(seconds / DT) + 1) / elapsed


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=100_000)
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated time per run [s]")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    steps = round(args.seconds / DT)
    cases = {
        "naive scalar loop (N = 50, extrapolated)": lambda: _naive_rate(50, steps),
        "run_batch neural, ideal rover": lambda: _batch_rate("neural", args.robots,
                                                             args.seconds, RoverParams()),
        "run_batch neural_bounded, ideal rover": lambda: _batch_rate(
            "neural_bounded", args.robots, args.seconds, RoverParams()),
        "run_batch backstepping, ideal rover": lambda: _batch_rate(
            "backstepping", args.robots, args.seconds, RoverParams()),
        "run_batch neural, lag k=5 + limits": lambda: _batch_rate(
            "neural", args.robots // 10, args.seconds, LAGGING),
    }
    # Round-robin over the cases in every repeat (a shared machine's load hits all alike);
    # ratios are taken within a repeat, then the median.
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, fn in cases.items():
            samples[name].append(fn())
    base = samples["naive scalar loop (N = 50, extrapolated)"]
    print(f"Batch closed loop, N = {args.robots} robots (lagging case N = {args.robots // 10}), "
          f"{steps + 1} samples of dt = {DT} s, median of {args.repeats}\n")
    print("| case | robot-steps/s | vs naive loop | target >= 10 M/s |")
    print("|---|---:|---:|---|")
    for name, rates in samples.items():
        rate = statistics.median(rates)
        ratio = statistics.median(r / b for r, b in zip(rates, base, strict=True))
        judged = name == "run_batch neural, ideal rover"
        meets = ("met" if rate >= TARGET else "missed") if judged else ""
        print(f"| {name} | {rate / 1e6:.2f} M | {ratio:.0f}x | {meets} |")


if __name__ == "__main__":
    main()
