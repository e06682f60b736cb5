"""Scalar controller step: time per call of the neural tracker's error + neuron + law.

Measures, in one run and on the same inputs:

* ``NeuralTracker.step`` (the object API the daemon calls: Pose/DesiredState in, Command out:
  eq 3 error, input checks, then ``neural_law``),
* ``neural_law`` alone (eqs 9-11 on a given eq 3 error: the one implementation of the law),
* a baseline written the straightforward numpy way (rotation matrix @ vector, np.exp,
  np.float64 scalars), computing the same step,
* for reference: the backstepping and pure-pursuit trackers, and the rover plant's
  ideal-actuator step (``step_rover``, what the simulator calls at ~1 kHz).

Prints a Markdown table: median over repeats of the mean time per call [us], and the
baseline's time divided by each (higher = faster than the baseline). Target: <= 3 us
per neural step.

Usage: python benchmarks/bench_controller.py [--repeats 15] [--calls 20000]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from neurotrack.controllers import (
    NeuralParams,
    NeuralTracker,
    make_tracker,
    neural_law,
)
from neurotrack.geometry import Command, DesiredState, Pose, tracking_error
from neurotrack.rover import RoverParams, RoverState, step_rover

TARGET_US = 3.0


def numpy_baseline_step(p: NeuralParams, vs: float, t_s: float, robot: np.ndarray,
                        desired: np.ndarray, vd: float, wd: float,
                        dt: float) -> tuple[float, float, float]:
    """The neural step as one would first write it with numpy (same math, same result)."""
    if not (np.all(np.isfinite(robot)) and np.all(np.isfinite(desired))):
        raise ValueError("non-finite input")
    th = robot[2]
    rot = np.array([[np.cos(th), np.sin(th), 0.0], [-np.sin(th), np.cos(th), 0.0],
                    [0.0, 0.0, 1.0]])
    e = rot @ (desired - robot)  # eq 3
    e_th = np.arctan2(np.sin(e[2]), np.cos(e[2]))
    r = 1.0 - np.exp(-t_s / p.tau_s) if p.tau_s > 0 else 1.0
    v = vs + r * vd * np.cos(e_th)
    w = r * wd + r * vd * (p.k2 * e[1] + p.k3 * np.sin(e_th))
    f, g = max(e[0], 0.0), max(-e[0], 0.0)
    rate = p.a + f + g
    v_eq = (p.b * f - p.d * g) / rate
    vs_next = float(np.clip(v_eq + (vs - v_eq) * np.exp(-rate * dt), -p.d, p.b))
    return float(v), float(w), vs_next


def _inputs(n: int) -> list[tuple[Pose, DesiredState]]:
    rng = np.random.default_rng(7)
    return [(Pose(*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)),
             DesiredState(*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi), 1.0, 0.5))
            for _ in range(n)]


def _time_per_call_us(body: Callable[[], None], calls: int) -> float:
    t0 = time.perf_counter()
    body()
    return (time.perf_counter() - t0) / calls * 1e6


def _bodies(calls: int) -> dict[str, Callable[[], None]]:
    cases = _inputs(256)
    p = NeuralParams()
    dt = 0.01
    idx = [k % len(cases) for k in range(calls)]
    tracker = NeuralTracker(p)
    back, pp = make_tracker("backstepping"), make_tracker("pure_pursuit")
    errors = [tracking_error(r, d) for r, d in cases]
    floats = [(e.e_d, e.e_l, e.e_theta) for e in errors]
    arrays = [(np.array([r.x, r.y, r.theta]), np.array([d.x, d.y, d.theta])) for r, d in cases]
    rover, state = RoverParams(), RoverState(0.0, 0.0, 0.0)
    cmd = Command(1.0, 0.5)

    def tracker_step() -> None:
        tracker.reset()
        for k in idx:
            tracker.step(*cases[k], dt)

    def law_only() -> None:
        vs = t = 0.0
        for k in idx:
            _, _, vs = neural_law(p, vs, t, *floats[k], 1.0, 0.5, dt)
            t += dt

    def numpy_naive() -> None:
        vs = t = 0.0
        for k in idx:
            _, _, vs = numpy_baseline_step(p, vs, t, *arrays[k], 1.0, 0.5, dt)
            t += dt

    def backstepping() -> None:
        for k in idx:
            back.step(*cases[k], dt)

    def pure_pursuit() -> None:
        for k in idx:
            pp.step(*cases[k], dt)

    def plant() -> None:
        for _ in idx:
            step_rover(rover, state, cmd, 0.001)

    return {"numpy baseline (neural)": numpy_naive, "NeuralTracker.step": tracker_step,
            "neural_law (eqs 9-11, error given)": law_only,
            "BacksteppingTracker.step": backstepping, "PurePursuitTracker.step": pure_pursuit,
            "step_rover (ideal, dt 1 ms)": plant}


def main() -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--calls", type=int, default=20_000)
    args = ap.parse_args()
    bodies = _bodies(args.calls)
    # Round-robin over the cases in every repeat, so a load change on a shared machine
    # hits all of them alike; ratios are taken within a repeat, then the median.
    samples: dict[str, list[float]] = {name: [] for name in bodies}
    for _ in range(args.repeats):
        for name, body in bodies.items():
            samples[name].append(_time_per_call_us(body, args.calls))
    base = samples["numpy baseline (neural)"]
    print(f"Scalar controller step, median of {args.repeats} x {args.calls} calls\n")
    print("| step | median [us/call] | best [us/call] | baseline / this | neural target <= 3 us |")
    print("|---|---:|---:|---:|---|")
    for name, us in samples.items():
        median_us = statistics.median(us)
        ratio = statistics.median(b / u for b, u in zip(base, us, strict=True))
        neural = name.startswith("NeuralTracker")
        meets = ("met" if median_us <= TARGET_US else "missed") if neural else ""
        print(f"| {name} | {median_us:.2f} | {min(us):.2f} | {ratio:.1f}x | {meets} |")
    print("\n(target judged on the median; 'best' is the fastest repeat, a hint of the"
          " unloaded cost on a shared machine)")


if __name__ == "__main__":
    main()
