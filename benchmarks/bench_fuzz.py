"""The long fuzz run: 100 000 hostile inputs per entry point, with a control loop beside it.

Every entry point of tests/fuzz/targets.py (MAVLink bytes on the autopilot link and
on the ground-station link, decoded mission-protocol messages, CAN frames, config
YAML, waypoint files in every format, link URLs) is fed ``--inputs`` seeded inputs
on the event loop, in slices of at most ``SLICE_S`` (2 ms), while the daemon's own
fixed-rate pump (``run_fixed_rate``, 50 Hz, an empty tick) runs on the same loop.
Per entry point it prints: inputs, unhandled exceptions (must be 0: an exception
out of the entry point, or one a MAVLink link had to contain), counted rejections
(inputs refused the protocol's or the parser's way), the loop rate and missed
ticks during the run, and the slowest single input.

    python benchmarks/bench_fuzz.py [--inputs 100000] [--seed 1] [--only NAME,...]

Exit status 1 if any entry point had an unhandled exception (the first few are
printed with their inputs).
"""

from __future__ import annotations

import argparse
import asyncio
import random
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from neurotrack.service.control.scheduler import LoopStats, TickTiming, run_fixed_rate  # noqa: E402

from neurotrack.link.clock import ScaledClock  # noqa: E402
from tests.fuzz.targets import TARGETS, Target  # noqa: E402

RATE_HZ = 50.0
SLICE_S = 0.002


async def fuzz_with_loop(target: Target, inputs: int, seed: int) -> dict[str, object]:
    """Feed ``inputs`` inputs between ticks of a 50 Hz pump on the same loop."""
    rng = random.Random(seed)
    stats, stop = LoopStats(), asyncio.Event()
    tick_times: list[float] = []

    async def tick(timing: TickTiming) -> None:
        stats.record(timing, 0.0, None)
        tick_times.append(time.perf_counter())

    pump = asyncio.ensure_future(run_fixed_rate(ScaledClock(), RATE_HZ, tick, stop, stats=stats))
    await asyncio.sleep(0.1)  # the pump is running
    missed0, first_tick = stats.missed, len(tick_times)
    unhandled: list[tuple[object, BaseException]] = []
    rejected, longest, done = 0, 0.0, 0
    began = time.perf_counter()
    while done < inputs:
        slice_end = time.perf_counter() + SLICE_S
        while done < inputs and time.perf_counter() < slice_end:
            value = target.generate(rng)
            t0 = time.perf_counter()
            try:
                rejected += target.run(value)
            except Exception as exc:  # the finding: collected with its input
                unhandled.append((value, exc))
            longest = max(longest, time.perf_counter() - t0)
            done += 1
        await asyncio.sleep(0)  # let the pump tick
    elapsed = time.perf_counter() - began
    await asyncio.sleep(2.0 / RATE_HZ)  # the tick after the last input
    missed = stats.missed - missed0
    stop.set()
    await pump
    during = tick_times[first_tick:]
    span = during[-1] - during[0] if len(during) > 1 else 0.0
    rate = (len(during) - 1) / span if span > 0 else 0.0
    return {"inputs": done, "unhandled": unhandled, "faults": target.faults(),
            "rejected": rejected, "rate_hz": rate, "missed": missed,
            "longest_ms": longest * 1e3, "elapsed_s": elapsed}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--only", help="comma-separated entry points (default: all)")
    args = parser.parse_args()
    names = args.only.split(",") if args.only else list(TARGETS)
    rows = ["| entry point | inputs | unhandled exceptions | rejections | loop rate (50 Hz) "
            "| missed ticks | slowest input | time |", "|---|---|---|---|---|---|---|---|"]
    failed = False
    for name in names:
        target = TARGETS[name]()
        try:
            r = asyncio.run(fuzz_with_loop(target, args.inputs, args.seed))
        finally:
            target.close()
        unhandled = r["unhandled"]
        assert isinstance(unhandled, list)
        bad = len(unhandled) + int(str(r["faults"]))
        failed = failed or bad > 0
        rows.append(f"| {name} | {r['inputs']:,} | {bad} | {r['rejected']:,} | "
                    f"{r['rate_hz']:.1f} Hz | {r['missed']} | {r['longest_ms']:.1f} ms | "
                    f"{r['elapsed_s']:.0f} s |")
        print(rows[-1], file=sys.stderr, flush=True)
        for value, exc in unhandled[:3]:
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            print(f"  {name}: {type(exc).__name__}: {str(exc)[:100]} at "
                  f"{frame.filename}:{frame.lineno} on {value!r:.200}", file=sys.stderr)
    print("\n".join(rows))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
