"""What a huge mission costs: the path check at upload, the build, and the daemon's ticks.

The mission of issue 10 (finding 1): 2000 items on the corners of a 14 km square
centred on the origin (every point within 10 km, so within MAX_RANGE_M; 28 000 km
of path). Before bounded path building it needed 56 million nodes (~0.14 s and
21 MB a leg) and ran the daemon out of memory at every restart.

Rows, in this process (tracemalloc peak = memory allocated by the step):

* ``fine sampling (before)``: the nodes 0.5 m sampling everywhere would need
  (counted, not built);
* ``check at upload``: ``pathcheck.path_problem`` (what the mission server runs);
* ``build``: ``WaypointPath.build`` from rest;
* ``refused``: the same mission with 100 m corners (config ``path.turn_radius_m``;
  1.9 M nodes, over the budget), refused by
  the check and by the build.

Then the real thing: ``neurotrack sim`` + ``neurotrack run --auto-engage`` over UDP
loopback (50 Hz), tracking a short mission; ``neurotrack upload`` sends the
2000-item mission; reported: upload time (COUNT to verified download), the
daemon's peak RSS growth, its children's peak RSS (the path worker process, then
multiprocessing's resource tracker), and missed ticks
(from the run log's tick times) from the upload until 3 s after it, which covers
the daemon's path build.

    python benchmarks/bench_path_budget.py [--no-daemon]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import socket
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

from neurotrack.service.config import load_config
from neurotrack.service.daemon import build_control
from neurotrack.service.mission.model import Mission, MissionItem, build_mission
from neurotrack.service.mission.pathcheck import path_problem

from neurotrack.frames import xy_enu_to_ned
from neurotrack.path_geometry import clean_points, fit_corners, lay_pieces
from neurotrack.speed_profile import grid_size
from neurotrack.waypoints import MAX_PATH_NODES, PathLimits, WaypointPath, path_nodes

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 50.0
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_NAV_WAYPOINT = 16
SIDE_M = 14_000.0


def square(side_m: float, n: int) -> list[tuple[float, float]]:
    corners = [(0.0, 0.0), (side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    return [(x - side_m / 2, y - side_m / 2) for x, y in (corners[i % 4] for i in range(n))]


def _run(work: Callable[[], Any]) -> Any:
    try:
        return work()
    except ValueError as exc:
        return exc


def measured(work: Callable[[], Any]) -> tuple[Any, float, float]:
    """(result or the exception, seconds, tracemalloc peak [MB]): timed in one run,
    memory traced in another (tracemalloc slows allocation-heavy code ~10x)."""
    began = time.perf_counter()
    result = _run(work)
    elapsed = time.perf_counter() - began
    tracemalloc.start()
    _run(work)
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return result, elapsed, peak


def fine_nodes(points: list[tuple[float, float]], limits: PathLimits) -> int:
    vertices, _ = clean_points(points)
    deflection, fillet, tangent = fit_corners(vertices, limits.corner_radius_m,
                                              [""] * len(vertices))
    pieces, _ = lay_pieces(vertices, deflection, fillet, tangent)
    return grid_size(pieces, 401)  # fine_m = inf: 0.5 m cells on every straight


def mission_of(points: list[tuple[float, float]]) -> Mission:
    """The mission the server would store for these local waypoints (MAV_FRAME_LOCAL_NED
    NAV_WAYPOINTs, decoded and validated as an upload is)."""
    items = [MissionItem(seq, MAV_FRAME_LOCAL_NED, MAV_CMD_NAV_WAYPOINT, *xy_enu_to_ned(x, y))
             for seq, (x, y) in enumerate(points)]
    return build_mission(items, origin=None, local_int_scale=None)


def stock_limits() -> PathLimits:
    """The path limits the daemon plans with from the stock config (a car's corners,
    as when the steering kind is not known: pass-through corners with their swerves)."""
    return build_control(load_config(None)).reference.path_limits


def in_process_rows() -> list[str]:
    big = wide = square(SIDE_M, 2000)
    stock = stock_limits()
    rounded = dataclasses.replace(stock, swerve_yaw_rate_rad_s=0.0)  # corners rounded inside
    wide_limits = dataclasses.replace(rounded, turn_radius_m=100.0)
    rows = [f"| fine sampling (before) | 2000 x 14 km | {fine_nodes(big, rounded):,} nodes "
            "| - | - |"]
    # (name, points, limits, the outcome the row is there to show: None = just report)
    checks: tuple[tuple[str, list[tuple[float, float]], PathLimits, bool | None], ...] = (
        ("check at upload, stock corners", big, stock, None),
        ("check at upload, rounded corners", big, rounded, True),
        ("refused: check", wide, wide_limits, False))
    for name, points, limits, accepted in checks:
        result, secs, peak = measured(lambda p=points, lim=limits: path_problem(
            mission_of(p), lim))
        verdict = ("accepted" if result is None else f"refused ({result[1][:48]}...)")
        if result is None:
            verdict += f", {path_nodes([(0.0, 0.0), *points], limits):,} samples"
        if accepted is not None and (result is None) != accepted:  # the row's premise
            raise RuntimeError(f"{name}: expected {'acceptance' if accepted else 'a refusal'}"
                               f", got {verdict}")
        rows.append(f"| {name} | {len(points)} items | {verdict} | {secs:.3f} s | {peak:.1f} MB |")
    for name, points, limits in (("build, rounded corners", big, rounded),
                                 ("refused: build", wide, wide_limits)):
        result, secs, peak = measured(lambda p=points, lim=limits: WaypointPath.build(p, lim))
        verdict = (f"refused ({str(result)[:48]}...)" if isinstance(result, ValueError)
                   else f"{len(result.waypoint_s)} waypoints, {result.length_m / 1e3:,.0f} km")
        rows.append(f"| {name} | {len(points)} items | {verdict} | {secs:.3f} s | {peak:.1f} MB |")
    return rows


# ------------------------------------------------------------------ the real daemon


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spawn(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("wb") as out:
        return subprocess.Popen([sys.executable, "-m", "neurotrack", *argv], cwd=ROOT,
                                stdout=out, stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _status_kb(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def _children_hwm_kb(pid: int) -> list[int]:
    """Peak RSS of each of the daemon's children [kB], largest first: its path worker
    process and multiprocessing's resource tracker."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    return sorted((_status_kb(int(child), "VmHWM") for child in children), reverse=True)


def _tick_times(state: Path) -> list[float]:
    runs = sorted((state / "runs").glob("run-*.csv"))
    if not runs:
        return []
    with runs[-1].open(newline="") as f:
        return [float(r["t"]) for r in csv.DictReader(f)]


def _write_waypoints(path: Path, points_enu: list[tuple[float, float]]) -> None:
    lines = ["QGC WPL 110"]
    for seq, (east, north) in enumerate(points_enu):
        lines.append(f"{seq}\t0\t1\t16\t0\t0\t0\t0\t{north:.3f}\t{east:.3f}\t0\t1")
    path.write_text("\n".join(lines) + "\n")


def _wait(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.1)
    raise RuntimeError(f"timed out waiting for {what}")


def _config_args(work: Path, config: str | None) -> list[str]:
    if config is None:
        return []
    path = work / "neurotrack.yaml"
    path.write_text(config)
    return ["--config", str(path)]


def daemon_rows(work: Path, label: str, config: str | None) -> list[str]:
    work.mkdir()
    state, link, gcs = work / "state", _free_udp_port(), _free_udp_port()
    small, big = work / "small.waypoints", work / "big.waypoints"
    _write_waypoints(small, [(0.0, 0.0), (30.0, 0.0), (30.0, 30.0)])
    _write_waypoints(big, square(SIDE_M, 2000))
    daemon = _spawn(["run", "--link", f"udpin:127.0.0.1:{link}", "--gcs",
                     f"udpin:127.0.0.1:{gcs}", "--rate", f"{RATE_HZ:g}", "--state-dir",
                     str(state), "--auto-engage", "--log-level", "warning",
                     *_config_args(work, config)], work / "daemon.log")
    sim = _spawn(["sim", "--mavlink", f"udpout:127.0.0.1:{link}"], work / "sim.log")
    upload = [sys.executable, "-m", "neurotrack", "upload", "--to", f"udpout:127.0.0.1:{gcs}"]
    try:
        time.sleep(1.0)
        first = subprocess.run([*upload, str(small)], check=False, capture_output=True,
                               text=True, timeout=60)
        if first.returncode != 0:
            log = (work / "daemon.log").read_text()
            raise RuntimeError(f"first upload failed: {first.stderr}{log}")
        _wait(lambda: len(_tick_times(state)) > 5 * RATE_HZ, 90.0, "the daemon's ticks")
        rss0, hwm0 = _status_kb(daemon.pid, "VmRSS"), _status_kb(daemon.pid, "VmHWM")
        ticks_before = len(_tick_times(state))
        began = time.monotonic()
        done = subprocess.run([*upload, str(big)], check=False, capture_output=True, text=True,
                              timeout=120)
        upload_s = time.monotonic() - began
        time.sleep(3.0)
        hwm1 = _status_kb(daemon.pid, "VmHWM")
        children_kb = _children_hwm_kb(daemon.pid)
        times = _tick_times(state)[ticks_before:]
    finally:
        _stop(daemon)
        _stop(sim)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    missed = sum(max(0, round(g * RATE_HZ) - 1) for g in gaps)
    for a, g in zip(times, gaps, strict=False):
        if g > 1.5 / RATE_HZ:
            print(f"gap {g * 1e3:.0f} ms at t = {a - times[0]:.2f} s", file=sys.stderr)
    outcome = (done.stdout or done.stderr).strip().splitlines()[-1][:90]
    return [
        f"| upload (daemon, {label}) | 2000 items | exit {done.returncode}: {outcome} "
        f"| {upload_s:.2f} s "
        f"| peak RSS +{max(0, hwm1 - max(rss0, hwm0)) / 1e3:.1f} MB; its children's peak RSS "
        f"{' + '.join(f'{kb / 1e3:.1f}' for kb in children_kb) or '0'} MB |",
        f"| ticks during it | {len(times)} ticks, {len(times) / RATE_HZ:.1f} s at {RATE_HZ:g} Hz "
        f"| {missed} missed, longest gap {max(gaps) * 1e3:.1f} ms | - | - |",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--no-daemon", action="store_true", help="only the in-process rows")
    args = parser.parse_args()
    rows = ["| step | mission | outcome | time | memory |", "|---|---|---|---|---|"]
    rows += in_process_rows()
    if not args.no_daemon:
        with tempfile.TemporaryDirectory() as tmp:
            rows += daemon_rows(Path(tmp) / "stock", "stock corners", None)
            rows += daemon_rows(Path(tmp) / "rounded", "rounded corners",
                                "path:\n  swerve_yaw_rate_rad_s: 0.0\n")
    print(f"path budget: MAX_PATH_NODES = {MAX_PATH_NODES:,}")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
