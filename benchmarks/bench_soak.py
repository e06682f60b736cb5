"""Soak: the daemon and the simulator for an hour of simulated time, missions looping.

    python benchmarks/bench_soak.py                      # 1 h at 10x: about 6 min
    python benchmarks/bench_soak.py --sim-hours 0.1      # a quick look

``neurotrack run`` and ``neurotrack sim`` run as processes over loopback UDP at
``--speedup`` (10 by default). The benchmark is the ground station: it uploads a
closed 5 m square (``auto_engage`` on, so each upload engages) and uploads it
again each time the daemon reports the mission complete, so the rover drives
loop after loop: tracking, stopping, holding, path builds, mission-store writes and
run-log rows all the time. Every ``--sample-s`` real seconds it reads the daemon's
resident memory (VmRSS) and open file descriptors from /proc, and the bytes in its
``runs/`` folder; the run logs are rotated at ``--run-log-max-mb`` and kept under
``--keep-mb`` (small by default, so rotation and retention happen within the hour).

It prints a table of the samples and a verdict against issue 9's soak criteria:
RSS growth under 5 MB (from the first sample after warm-up to the last), open
files constant, ``runs/`` never over the configured cap; and the run-log bytes per
simulated hour of driving, to size the defaults (a week of missions in under 200
MB). Exit status 1 if a criterion fails.
"""

from __future__ import annotations

import argparse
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
SIDE_M = 5.0  # each mission: a square of this side ahead and to the left of the rover
RSS_GROWTH_LIMIT_MB = 5.0
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_NAV_WAYPOINT = 16


@dataclass
class Sample:
    real_s: float
    sim_s: float
    rss_mb: float
    fds: int
    runs_bytes: int
    missions: int


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def _fds(pid: int) -> int:
    """Open descriptors, the fewest of five looks 0.25 s apart: a file open for one job
    (the mission store's temp file, a rotated log and its .gz while it is compressed)
    is not one kept open."""
    counts = []
    for _ in range(5):
        counts.append(len(os.listdir(f"/proc/{pid}/fd")))
        time.sleep(0.25)
    return min(counts)


def _dir_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) if folder.exists() else 0


def _spawn(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MAVLINK20": "1"}
    env.pop("NOTIFY_SOCKET", None)
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "neurotrack", *argv], cwd=ROOT,
                                stdout=out, stderr=subprocess.STDOUT, env=env)


def _rover_pose(runs: Path) -> tuple[float, float, float]:
    """The rover's pose (ENU x, y, heading) in the daemon's newest run-log row; the
    origin facing east before there is one."""
    live = sorted(runs.glob("run-*.csv")) if runs.exists() else []
    if live:
        with live[-1].open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            for line in reversed(f.read().decode("ascii", "replace").splitlines()[1:]):
                fields = line.split(",")
                try:
                    return float(fields[2]), float(fields[3]), float(fields[4])
                except (IndexError, ValueError):
                    continue
    return 0.0, 0.0, 0.0


def _square(pose: tuple[float, float, float]) -> list[tuple[float, float]]:
    """A closed square from the rover's pose: ahead, left, back, home (ENU)."""
    x, y, theta = pose
    hx, hy = math.cos(theta) * SIDE_M, math.sin(theta) * SIDE_M
    nx, ny = -hy, hx
    return [(x + hx, y + hy), (x + hx + nx, y + hy + ny), (x + nx, y + ny), (x, y)]


def _upload(gcs_port: int, runs: Path) -> None:
    os.environ.setdefault("MAVLINK20", "1")
    from neurotrack.service.mission.client import UploadTransfer, run_transfer
    from neurotrack.service.mission.protocol import MissionItem
    from pymavlink import mavutil

    square = _square(_rover_pose(runs))
    items = [MissionItem(seq=i, frame=MAV_FRAME_LOCAL_NED, command=MAV_CMD_NAV_WAYPOINT,
                         x=north, y=east) for i, (east, north) in enumerate(square)]
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255,
                                      source_component=190)
    try:
        outcome = run_transfer(conn, UploadTransfer(items, send=conn.mav.send,
                                                    clock=time.monotonic))
    finally:
        conn.close()
    if not outcome.ok:
        raise RuntimeError(f"upload refused: {outcome.reason}")


def _stop(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
    return proc.returncode


def soak(args: argparse.Namespace, tmp: Path) -> tuple[list[Sample], dict[str, float]]:
    link, gcs = _free_udp_port(), _free_udp_port()
    state = tmp / "state"
    config = tmp / "neurotrack.yaml"
    config.write_text(f"storage:\n  run_log_max_mb: {args.run_log_max_mb}\n"
                      f"  run_logs_keep_mb: {args.keep_mb}\n")
    daemon_log = tmp / "daemon.log"
    daemon = _spawn(["run", "--config", str(config), "--link", f"udpin:127.0.0.1:{link}",
                     "--gcs", f"udpin:127.0.0.1:{gcs}", "--state-dir", str(state),
                     "--speedup", f"{args.speedup:g}", "--auto-engage"], daemon_log)
    sim = None
    try:
        _wait_for(lambda: "event=ready" in daemon_log.read_text(), daemon, 60.0)
        _upload(gcs, state / "runs")
        sim_s = args.sim_hours * 3600.0
        sim = _spawn(["sim", "--mavlink", f"udpout:127.0.0.1:{link}", "--speedup",
                      f"{args.speedup:g}", "--duration", f"{sim_s:g}"], tmp / "sim.log")
        return _sample(args, daemon, sim, daemon_log, state, gcs, sim_s)
    finally:
        for proc in (sim, daemon):
            if proc is not None:
                _stop(proc)


def _wait_for(predicate: object, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    assert callable(predicate)
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if proc.poll() is not None:
            raise RuntimeError(f"the daemon exited {proc.returncode}")
        if time.monotonic() > deadline:
            raise RuntimeError("the daemon did not come up")
        time.sleep(0.1)


def _sample(args: argparse.Namespace, daemon: subprocess.Popen[bytes],
            sim: subprocess.Popen[bytes], daemon_log: Path, state: Path, gcs: int,
            sim_s: float) -> tuple[list[Sample], dict[str, float]]:
    began = time.monotonic()
    samples: list[Sample] = []
    uploads, completed_seen, next_sample, rest_line = 1, 0, 0.0, -1
    ends: list[str] = []
    cap_bytes = int(args.keep_mb * 1024 * 1024)
    max_runs = 0
    while sim.poll() is None and time.monotonic() - began < sim_s / args.speedup + 60.0:
        if daemon.poll() is not None:
            raise RuntimeError(f"the daemon exited {daemon.returncode}")
        text = daemon_log.read_text()
        completed_seen = text.count("new=holding reason='mission complete'")
        states = [line for line in text.splitlines() if "event=state " in line]
        at_rest = states and (" new=holding " in states[-1] or " new=idle " in states[-1])
        if at_rest and len(states) != rest_line:  # done, or stopped for a reason: again
            rest_line = len(states)
            ends.append(states[-1].split("reason=", 1)[-1])
            _upload(gcs, state / "runs")
            uploads += 1
        max_runs = max(max_runs, _dir_bytes(state / "runs"))
        elapsed = time.monotonic() - began
        if elapsed >= next_sample:
            next_sample += args.sample_s
            samples.append(Sample(elapsed, elapsed * args.speedup, _rss_mb(daemon.pid),
                                  _fds(daemon.pid), _dir_bytes(state / "runs"), completed_seen))
        time.sleep(0.2)
    samples.append(Sample(time.monotonic() - began, (time.monotonic() - began) * args.speedup,
                          _rss_mb(daemon.pid), _fds(daemon.pid), _dir_bytes(state / "runs"),
                          completed_seen))
    text = daemon_log.read_text()
    overruns = [line for line in text.splitlines() if "event=overrun" in line]
    missed = int(overruns[-1].rsplit("total=", 1)[1].split()[0]) if overruns else 0
    files = sorted(p.name for p in (state / "runs").iterdir())
    extra = {"uploads": uploads, "cap_bytes": cap_bytes, "max_runs_bytes": max_runs,
             "missed_ticks": missed, "run_files": len(files),
             "stale_stops": text.count("reason='pose stale or rejected'"),
             "other_ends": sum(1 for e in ends if e != "'mission complete'")}
    others = sorted({e for e in ends if e != "'mission complete'"})
    if others:
        print("re-uploaded after:", "; ".join(others))
    return samples, extra


def report(args: argparse.Namespace, samples: list[Sample], extra: dict[str, float]) -> int:
    print(f"soak: {args.sim_hours:g} h simulated at {args.speedup:g}x, run logs rotated at "
          f"{args.run_log_max_mb:g} MB and kept under {args.keep_mb:g} MB")
    print("| real s | sim s (nominal) | RSS MB | open fds | runs/ MB | missions done |")
    print("|---|---|---|---|---|---|")
    for s in samples:
        print(f"| {s.real_s:.0f} | {s.sim_s:.0f} | {s.rss_mb:.1f} | {s.fds} | "
              f"{s.runs_bytes / 2**20:.2f} | {s.missions} |")
    warm = next((s for s in samples if s.missions >= 1), samples[0])
    growth = samples[-1].rss_mb - warm.rss_mb
    fds = {s.fds for s in samples if s.real_s >= warm.real_s}  # after start-up
    over_cap = extra["max_runs_bytes"] > extra["cap_bytes"]
    # Bytes per simulated hour while the runs/ folder was still below the cap (before
    # retention deleted anything): what a week of looping missions would write.
    below = [s for s in samples if s.runs_bytes < 0.9 * extra["cap_bytes"] and s.sim_s > 0]
    rate = below[-1].runs_bytes / below[-1].sim_s * 3600.0 if below else float("nan")
    print()
    print(f"missions completed: {samples[-1].missions} (uploads {extra['uploads']:.0f}, "
          f"{extra['other_ends']:.0f} after a stop for another reason); "
          f"missed ticks {extra['missed_ticks']:.0f}; stale-pose stops {extra['stale_stops']:.0f}")
    print(f"RSS: {samples[0].rss_mb:.1f} MB at start, {warm.rss_mb:.1f} MB after the first "
          f"mission, {samples[-1].rss_mb:.1f} MB at the end: growth {growth:+.2f} MB "
          f"(limit {RSS_GROWTH_LIMIT_MB:g})")
    later = next((s for s in samples if s.sim_s >= 600.0), samples[-1])
    print(f"RSS growth after the first 10 simulated minutes: "
          f"{samples[-1].rss_mb - later.rss_mb:+.2f} MB")
    print(f"open fds after the first mission: {min(fds)}..{max(fds)} (at start-up "
          f"{samples[0].fds})")
    print(f"runs/: at most {extra['max_runs_bytes'] / 2**20:.2f} MB of a "
          f"{extra['cap_bytes'] / 2**20:.2f} MB cap, {extra['run_files']:.0f} files at the end")
    print(f"run-log bytes per simulated hour of looping missions: {rate / 2**20:.2f} MB "
          f"(rotated files compressed; a week of it, 24/7: {rate * 168 / 2**20:.0f} MB)")
    ok = growth < RSS_GROWTH_LIMIT_MB and len(fds) == 1 and not over_cap
    print("verdict:", "PASS" if ok else "FAIL")
    return 0 if ok else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-hours", type=float, default=1.0, help="simulated hours")
    parser.add_argument("--speedup", type=float, default=10.0)
    parser.add_argument("--sample-s", type=float, default=30.0, help="real seconds between samples")
    parser.add_argument("--run-log-max-mb", type=float, default=2.0)
    parser.add_argument("--keep-mb", type=float, default=6.0)
    parser.add_argument("--work-dir", type=Path, help="keep the state dir and logs here")
    args = parser.parse_args()
    if args.work_dir is not None:  # kept afterwards (daemon.log, runs/)
        args.work_dir.mkdir(parents=True, exist_ok=True)
        samples, extra = soak(args, args.work_dir)
    else:
        with tempfile.TemporaryDirectory(prefix="neurotrack-soak-") as tmp:
            samples, extra = soak(args, Path(tmp))
    return report(args, samples, extra)


if __name__ == "__main__":
    sys.exit(main())
