"""Benchmark: the daemon's control loop against the simulator over UDP, in real time.

For each control rate (50 Hz and 100 Hz) the real simulator (``neurotrack sim``)
and the real daemon (``neurotrack run``) run as separate processes on loopback
UDP at speedup 1, with a long mission so the daemon is tracking throughout. Over
a measurement window (default 20 s) it reports, from the daemon's own run log:

* period jitter |tick start - deadline|, p50 and p99;
* the age of the pose each tick used, p50 and p99;
* compute per tick (the control work: safety, reference, tracker, final guard;
  not the setpoint's UDP send), p50 and p99;
* missed ticks;
* the control tick alone (``ControlLoop.tick`` in one process, fake poses): back
  to back (warm caches, the compute floor) and after sleeping one period before
  each tick, as the daemon does (cold caches, CPU idle states): the gap between
  the two is the machine's wake-up cost, not work the daemon does;

and, from /proc/PID/stat, the daemon process's CPU share of one core.

Baseline, measured in the same run at the same rates: a bare fixed-rate pump
(the daemon's own ``run_fixed_rate`` with an empty tick, in its own process), so
the jitter and CPU ratios show what the daemon adds over the cost of just
waking up on time in Python on this machine. The pump runs twice: with the
daemon's clock (asyncio, then a bounded precise ``time.sleep`` for the last
1.5 ms) and with a plain asyncio wait (``precise_wait_s=0``, the clock before
that change), so the jitter gained and the CPU it costs are measured side by side.

Usage:  python benchmarks/bench_daemon.py [--duration S] [--rates 50,100] [--no-docs]

The table is printed and written into docs/BENCHMARKS.md under "## Daemon"
(replacing that section only). Targets: compute p50 <= 200 us, jitter p99 <= 2 ms,
CPU <= 10 % of a core at 50 Hz.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "BENCHMARKS.md"
CLK_TCK = os.sysconf("SC_CLK_TCK")
MISSION = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.5)]  # 80 m: ~100 s of tracking
STARTUP_TIMEOUT_S = 60.0

BASELINE_CODE = """
import asyncio, json, os, sys, time
from neurotrack.link.clock import ScaledClock
from neurotrack.service.control.scheduler import LoopStats, run_fixed_rate
rate, duration, precise = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
async def main():
    clock, stats = ScaledClock(precise_wait_s=precise), LoopStats(window=100000)
    async def tick(timing):
        return None
    t0, c0 = time.monotonic(), os.times()
    await run_fixed_rate(clock, rate, tick, asyncio.Event(), max_ticks=int(rate * duration),
                         stats=stats)
    t1, c1 = time.monotonic(), os.times()
    s = stats.summary(clock.now())
    cpu = (c1.user + c1.system - c0.user - c0.system) / (t1 - t0)
    print(json.dumps({"jitter_p50": s.jitter_p50_s, "jitter_p99": s.jitter_p99_s,
                      "compute_p50": s.compute_p50_s, "compute_p99": s.compute_p99_s,
                      "cpu": cpu, "missed": s.missed, "ticks": s.ticks}))
asyncio.run(main())
"""


@dataclass(frozen=True)
class Result:
    """One measurement (times in seconds, cpu as a fraction of one core)."""

    rate_hz: float
    jitter_p50: float
    jitter_p99: float
    pose_age_p50: float
    pose_age_p99: float
    compute_p50: float
    compute_p99: float
    cpu: float
    missed: int
    ticks: int


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _quantile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime


def _upload_mission(work: Path, gcs_port: int) -> None:
    """Upload MISSION to the daemon as an operator does (a stored mission is never driven
    by a restarted daemon until the operator engages: the engage and restart rules)."""
    path = work / "mission.yaml"
    path.write_text("frame: local\nwaypoints:\n" + "".join(
        f"  - {{x: {x}, y: {y}}}\n" for x, y in MISSION))
    subprocess.run([sys.executable, "-m", "neurotrack", "upload", str(path), "--to",
                    f"udpout:127.0.0.1:{gcs_port}"], cwd=ROOT, check=True, timeout=60,
                   capture_output=True)


def _spawn(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "neurotrack", *argv], cwd=ROOT,
                                stdout=out, stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _runlog_rows(state_dir: Path) -> list[dict[str, str]]:
    runs = sorted((state_dir / "runs").glob("run-*.csv"))
    if not runs:
        return []
    with runs[-1].open(newline="") as f:
        return list(csv.DictReader(f))


def _wait_tracking(state_dir: Path, daemon: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        if daemon.poll() is not None:
            raise RuntimeError(f"daemon exited with {daemon.returncode}")
        if any(r["state"] == "tracking" for r in _runlog_rows(state_dir)[-50:]):
            return
        time.sleep(0.2)
    raise RuntimeError("the daemon did not start tracking")


def measure_daemon(rate_hz: float, duration_s: float, work: Path) -> Result:
    """Run sim + daemon in real time; measure the daemon over ``duration_s``."""
    state = work / f"state-{rate_hz:g}"
    state.mkdir(parents=True)
    port, gcs_port = _free_port(), _free_port()
    daemon = _spawn(["run", "--link", f"udpin:127.0.0.1:{port}", "--gcs",
                     f"udpin:127.0.0.1:{gcs_port}", "--rate", f"{rate_hz:g}", "--state-dir",
                     str(state), "--auto-engage", "--log-level", "warning"],
                    work / f"daemon-{rate_hz:g}.log")
    _upload_mission(work, gcs_port)
    sim = _spawn(["sim", "--mavlink", f"udpout:127.0.0.1:{port}"], work / f"sim-{rate_hz:g}.log")
    try:
        _wait_tracking(state, daemon)
        t0, cpu0, rows0 = time.monotonic(), _cpu_seconds(daemon.pid), len(_runlog_rows(state))
        time.sleep(duration_s)
        t1, cpu1 = time.monotonic(), _cpu_seconds(daemon.pid)
    finally:
        _stop(daemon)
        _stop(sim)
    rows = _runlog_rows(state)[rows0:rows0 + int(rate_hz * duration_s)]
    tracking = [r for r in rows if r["state"] == "tracking"]
    jitter = [abs(float(r["jitter_s"])) for r in rows]
    compute = [float(r["compute_s"]) for r in tracking]
    age = [float(r["pose_age_s"]) for r in tracking if r["pose_age_s"]]
    expected = (float(rows[-1]["t"]) - float(rows[0]["t"])) * rate_hz + 1 if rows else 0
    return Result(rate_hz, _quantile(jitter, 0.5), _quantile(jitter, 0.99),
                  _quantile(age, 0.5), _quantile(age, 0.99), _quantile(compute, 0.5),
                  _quantile(compute, 0.99), (cpu1 - cpu0) / (t1 - t0),
                  max(0, round(expected) - len(rows)), len(rows))


def measure_baseline(rate_hz: float, duration_s: float, precise_wait_s: float | None = None
                     ) -> Result:
    """The bare pump with an empty tick, in its own process.

    ``precise_wait_s``: the clock's precise final wait [s]; None = the daemon's default.
    """
    import json

    from neurotrack.link.clock import PRECISE_WAIT_S

    precise = PRECISE_WAIT_S if precise_wait_s is None else precise_wait_s
    out = subprocess.run([sys.executable, "-c", BASELINE_CODE, f"{rate_hz:g}", f"{duration_s:g}",
                          f"{precise:g}"],
                         cwd=ROOT, capture_output=True, text=True, check=True,
                         timeout=duration_s * 3 + 30).stdout
    d = json.loads(out.strip().splitlines()[-1])
    return Result(rate_hz, d["jitter_p50"], d["jitter_p99"], math.nan, math.nan,
                  d["compute_p50"], d["compute_p99"], d["cpu"], d["missed"], d["ticks"])


HOT_TICK_CODE = """
import json, sys, time
from neurotrack.geometry import Pose
from neurotrack.service.config import load_config
from neurotrack.service.daemon import build_control
from neurotrack.service.control.scheduler import RateScheduler
from neurotrack.service.transports.base import PoseSample, VehicleStatus
control = build_control(load_config(None, {"loop.rate_hz": float(sys.argv[1])}))
control.set_mission([(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.5)], 0)
dt = 1.0 / float(sys.argv[1])
sched, t, x, times = RateScheduler(1.0 / dt, 0.0), 0.0, 0.0, []
sleep_s = float(sys.argv[2])
for i in range(3000 if sleep_s == 0.0 else 700):
    if sleep_s:
        time.sleep(sleep_s)
    control.on_vehicle(VehicleStatus(True, True, "GUIDED", t))
    control.on_pose(PoseSample(Pose(x, 0.0, 0.0), t))
    began = time.perf_counter()
    record = control.tick(sched.on_wake(t))
    times.append(time.perf_counter() - began)
    x += record.command.v * dt
    t += dt
assert record.state == "tracking", record.state
times = sorted(times[200:])
print(json.dumps({"p50": times[len(times) // 2], "p99": times[int(0.99 * len(times))]}))
"""


def measure_hot_tick(rate_hz: float, sleep_s: float = 0.0) -> tuple[float, float]:
    """ControlLoop.tick alone in one process: p50, p99 [s].

    ``sleep_s = 0``: back to back (warm caches); otherwise the process sleeps that
    long before each tick, as the daemon does between deadlines.
    """
    import json

    out = subprocess.run([sys.executable, "-c", HOT_TICK_CODE, f"{rate_hz:g}", f"{sleep_s:g}"],
                         cwd=ROOT,
                         capture_output=True, text=True, check=True, timeout=120).stdout
    d = json.loads(out.strip().splitlines()[-1])
    return float(d["p50"]), float(d["p99"])


def _us(x: float) -> str:
    return "-" if math.isnan(x) else f"{x * 1e6:.0f}"


def _ratio(a: float, b: float) -> str:
    return "-" if math.isnan(a) or math.isnan(b) or b == 0 else f"{a / b:.1f}x"


Hot = dict[float, tuple[tuple[float, float], tuple[float, float]]]


def table(results: list[tuple[Result, Result, Result]], hot: Hot) -> str:
    """A markdown table: daemon vs bare pump, per rate; and the pump with asyncio only."""
    lines = ["| rate | metric | daemon | bare pump (baseline) | ratio | bare pump, asyncio-only "
             "wait |",
             "|---|---|---|---|---|---|"]
    for d, b, a in results:
        rate = f"{d.rate_hz:g} Hz"
        (hp50, hp99), (sp50, sp99) = hot[d.rate_hz]
        lines.append(f"| {rate} | control tick alone, back to back, p50 / p99 [us] | "
                     f"{_us(hp50)} / {_us(hp99)} | - | - | - |")
        lines.append(f"| {rate} | control tick alone, after sleeping one period, p50 / p99 "
                     f"[us] | {_us(sp50)} / {_us(sp99)} | - | - | - |")
        for name, dv, bv, av in (
                ("jitter p50 [us]", d.jitter_p50, b.jitter_p50, a.jitter_p50),
                ("jitter p99 [us]", d.jitter_p99, b.jitter_p99, a.jitter_p99),
                ("compute p50 [us]", d.compute_p50, b.compute_p50, a.compute_p50),
                ("compute p99 [us]", d.compute_p99, b.compute_p99, a.compute_p99)):
            lines.append(f"| {rate} | {name} | {_us(dv)} | {_us(bv)} | {_ratio(dv, bv)} | "
                         f"{_us(av)} |")
        lines.append(f"| {rate} | pose age at use p50 / p99 [us] | {_us(d.pose_age_p50)} / "
                     f"{_us(d.pose_age_p99)} | - | - | - |")
        lines.append(f"| {rate} | CPU [% of one core] | {d.cpu * 100:.1f} | {b.cpu * 100:.1f} "
                     f"| {_ratio(d.cpu, b.cpu)} | {a.cpu * 100:.1f} |")
        lines.append(f"| {rate} | ticks / missed | {d.ticks} / {d.missed} | {b.ticks} / "
                     f"{b.missed} | - | {a.ticks} / {a.missed} |")
    return "\n".join(lines)


def _verdict(results: list[tuple[Result, Result, Result]]) -> str:
    checks = []
    for d, _, _ in results:
        checks.append(f"{d.rate_hz:g} Hz: compute p50 {_us(d.compute_p50)} us "
                      f"({'ok' if d.compute_p50 <= 200e-6 else 'ABOVE'} target 200 us), "
                      f"jitter p99 {_us(d.jitter_p99)} us "
                      f"({'ok' if d.jitter_p99 <= 2e-3 else 'ABOVE'} target 2000 us)")
        if d.rate_hz == 50.0:
            checks.append(f"50 Hz: CPU {d.cpu * 100:.1f} % "
                          f"({'ok' if d.cpu <= 0.10 else 'ABOVE'} target 10 %)")
    return "\n".join(f"- {c}" for c in checks)


HISTORY = "\n### History\n"


def write_docs(text: str) -> None:
    """Replace (or append) the "## Daemon" section of docs/BENCHMARKS.md.

    A "### History" subsection in it (earlier runs, written by hand) is kept.
    """
    old = DOCS.read_text() if DOCS.exists() else "# Benchmarks\n"
    start = old.find("\n## Daemon\n")
    if start < 0:
        new = old.rstrip("\n") + "\n\n" + text
    else:
        end = old.find("\n## ", start + 1)
        section = old[start:] if end < 0 else old[start:end]
        kept = section.find(HISTORY)
        if kept >= 0:
            text = text.rstrip("\n") + "\n" + section[kept:].rstrip("\n") + "\n"
        new = old[:start + 1] + text + ("" if end < 0 else "\n" + old[end + 1:])
    DOCS.write_text(new.rstrip("\n") + "\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per rate")
    parser.add_argument("--rates", default="50,100", help="comma-separated rates [Hz]")
    parser.add_argument("--no-docs", action="store_true", help="do not touch docs/BENCHMARKS.md")
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    results = []
    hot = {rate: (measure_hot_tick(rate), measure_hot_tick(rate, 1.0 / rate)) for rate in rates}
    with tempfile.TemporaryDirectory(prefix="bench-daemon-") as tmp:
        for rate in rates:
            daemon = measure_daemon(rate, args.duration, Path(tmp))
            baseline = measure_baseline(rate, args.duration)
            asyncio_only = measure_baseline(rate, args.duration, precise_wait_s=0.0)
            results.append((daemon, baseline, asyncio_only))
    load = os.getloadavg()
    when = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = table(results, hot)
    text = (f"## Daemon\n\n`python benchmarks/bench_daemon.py` ({when}, {args.duration:g} s per "
            f"rate, real time, simulator and daemon as processes over loopback UDP; load "
            f"average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} cores). "
            f"Quantiles over the window; the baseline is the same fixed-rate pump with an "
            f"empty tick (last column: the same pump waiting with asyncio only, the clock "
            f"before the precise final wait). Compute is the control work of a tick (not "
            f"the UDP send); the two "
            f"'control tick alone' rows separate the work itself from the cost of running it "
            f"right after a sleep.\n\n{body}\n\n{_verdict(results)}\n")
    print(text)
    if not args.no_docs:
        write_docs(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
