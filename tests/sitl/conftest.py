"""Shared SITL fixtures: the real simulator and the real daemon as processes.

Both are started as ``python -m neurotrack ...`` on free loopback UDP ports with
the same accelerated clock (``--speedup``), exactly as an operator would run
them. The daemon is started first and the simulator once the daemon is waiting
for its heartbeat, so the simulator's clock (which fault times and the
ground-truth log use) starts with the daemon already listening.

The mission is uploaded over the GCS link with the project's mission client
(:mod:`neurotrack.service.mission.client`) once the daemon is up, before the
simulator starts: with ``--auto-engage`` the daemon engages the vehicle as soon as
it is heard, so tracking begins a few simulated seconds after the simulator does.
A mission written to the store before the daemon starts is the restart case: it is
never driven until the operator engages (the engage and restart rules).

Analysis reads the simulator's ground-truth CSV (one row per physics step) and
the daemon's run log and stderr once the processes have ended.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from neurotrack.service.mission.model import build_mission
from neurotrack.service.mission.protocol import MissionItem
from neurotrack.service.mission.store import MissionStore

ROOT = Path(__file__).resolve().parents[2]
SPEEDUP = 4.0
STARTUP_TIMEOUT_S = 30.0  # real seconds for a process to come up on a loaded machine
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_NAV_WAYPOINT = 16



def free_udp_port() -> int:
    """A loopback UDP port nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def local_items(points_enu: Sequence[tuple[float, float]]) -> list[MissionItem]:
    """NAV_WAYPOINT items in MAV_FRAME_LOCAL_NED (x north, y east) for ENU points."""
    return [MissionItem(seq=i, frame=MAV_FRAME_LOCAL_NED, command=MAV_CMD_NAV_WAYPOINT,
                        x=north, y=east) for i, (east, north) in enumerate(points_enu)]


@dataclass(frozen=True)
class TruthRow:
    """One physics step of the simulator's ground truth (ENU, SI)."""

    t: float
    x: float
    y: float
    theta: float
    v: float
    w: float
    v_cmd: float
    w_cmd: float
    mode: str
    armed: bool


def read_truth(path: Path) -> list[TruthRow]:
    """The ground-truth log as rows."""
    with path.open(newline="") as f:
        return [TruthRow(float(r["t"]), float(r["x"]), float(r["y"]), float(r["theta"]),
                         float(r["v"]), float(r["w"]), float(r["v_cmd"]), float(r["w_cmd"]),
                         r["mode"], r["armed"] == "1") for r in csv.DictReader(f)]


def read_runlog(state_dir: Path) -> list[dict[str, str]]:
    """The daemon's run log rows (the newest run in the state directory)."""
    runs = sorted((state_dir / "runs").glob("run-*.csv"))
    assert runs, f"no run log in {state_dir / 'runs'}"
    with runs[-1].open(newline="") as f:
        return list(csv.DictReader(f))


def read_runlogs(state_dir: Path) -> list[list[dict[str, str]]]:
    """Every run log in the state directory, oldest first (one per daemon run; a run's
    closed log is gzip-compressed, the live one is not)."""
    import gzip

    out = []
    for path in sorted((state_dir / "runs").glob("run-*.csv*")):
        opener = gzip.open if path.suffix == ".gz" else open
        with opener(path, "rt", newline="") as f:
            out.append(list(csv.DictReader(f)))
    return out


def closest_approach_m(truth: Sequence[TruthRow], x: float, y: float) -> float:
    """How close the true rover came to (x, y) [m]."""
    return min(math.hypot(r.x - x, r.y - y) for r in truth)


def states_in_order(runlog: Sequence[dict[str, str]]) -> list[str]:
    """The run log's state column with repeats collapsed (idle, tracking, ...)."""
    out: list[str] = []
    for row in runlog:
        if not out or out[-1] != row["state"]:
            out.append(row["state"])
    return out


@dataclass
class Sitl:
    """One simulator + daemon pair on free ports; stopped (and reaped) at teardown."""

    tmp: Path
    speedup: float = SPEEDUP
    link_port: int = field(default_factory=free_udp_port)
    gcs_port: int = field(default_factory=free_udp_port)
    daemon: subprocess.Popen[bytes] | None = None
    sim: subprocess.Popen[bytes] | None = None
    duration_s: float | None = None
    sim_overran: bool = False
    link: str | None = None  # the daemon's autopilot link; None: udpin on link_port

    @property
    def state_dir(self) -> Path:
        return self.tmp / "state"

    @property
    def truth_path(self) -> Path:
        return self.tmp / "truth.csv"

    @property
    def daemon_log(self) -> Path:
        return self.tmp / "daemon.log"

    def daemon_text(self) -> str:
        return self.daemon_log.read_text() if self.daemon_log.exists() else ""

    def store_mission(self, points_enu: Sequence[tuple[float, float]]) -> None:
        """Write the mission the daemon reloads at start-up (held, or driven once the
        operator engages, as mission.on_start says: never driven at start by itself)."""
        mission = build_mission(local_items(points_enu), None, 1e4)
        MissionStore(self.state_dir / "mission.json").save(mission)

    def upload_mission(self, points_enu: Sequence[tuple[float, float]]) -> None:
        """Upload a mission to the running daemon over its GCS link, as an operator does
        (with --auto-engage the daemon then engages the vehicle once it is heard)."""
        from neurotrack.service.mission.client import UploadTransfer, run_transfer
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.gcs_port}",
                                          source_system=255, source_component=190)
        try:
            transfer = UploadTransfer(local_items(points_enu), send=conn.mav.send,
                                      clock=time.monotonic)
            outcome = run_transfer(conn, transfer)
        finally:
            conn.close()
        assert outcome.ok, outcome.reason

    def _spawn(self, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("NOTIFY_SOCKET", None)
        with log.open("wb") as out:
            return subprocess.Popen([sys.executable, "-m", "neurotrack", *argv], cwd=ROOT,
                                    stdout=out, stderr=subprocess.STDOUT, env=env)

    def start_daemon(self, *extra: str, config: str | None = None) -> None:
        """Start ``neurotrack run`` and wait until it is waiting for the vehicle."""
        argv = ["run", "--link", self.link or f"udpin:127.0.0.1:{self.link_port}",
                "--gcs", f"udpin:127.0.0.1:{self.gcs_port}", "--state-dir", str(self.state_dir),
                "--speedup", f"{self.speedup:g}", *extra]
        if config is not None:
            path = self.tmp / "neurotrack.yaml"
            path.write_text(config)
            argv += ["--config", str(path)]
        self.daemon = self._spawn(argv, self.daemon_log)
        self.wait_for(lambda: "event=opening" in self.daemon_text(), "daemon start-up",
                      proc=self.daemon)

    def start_sim(self, *extra: str, duration_s: float, faults: str | None = None,
                  mavlink: str | None = None) -> None:
        """Start ``neurotrack sim`` sending to the daemon (or to ``mavlink``), logging
        ground truth."""
        self.duration_s = duration_s
        argv = ["sim", "--mavlink", mavlink or f"udpout:127.0.0.1:{self.link_port}",
                "--speedup", f"{self.speedup:g}", "--duration", f"{duration_s:g}",
                "--log", str(self.truth_path), *extra]
        if faults is not None:
            path = self.tmp / "faults.yaml"
            path.write_text(faults)
            argv += ["--faults", str(path)]
        self.sim = self._spawn(argv, self.tmp / "sim.log")

    def wait_for(self, predicate: object, what: str, *, timeout_s: float = STARTUP_TIMEOUT_S,
                 proc: subprocess.Popen[bytes] | None = None) -> None:
        """Poll a condition with a real-time deadline (fails naming ``what``)."""
        assert callable(predicate)
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if proc is not None and proc.poll() is not None:
                pytest.fail(f"{what}: process exited {proc.returncode}\n{self.daemon_text()}")
            if time.monotonic() > deadline:
                pytest.fail(f"{what}: not within {timeout_s} s\n{self.daemon_text()[-3000:]}")
            time.sleep(0.05)

    def _truth_reached(self, t_s: float) -> bool:
        """True once the ground-truth log has a row at or after ``t_s``."""
        if not self.truth_path.exists():
            return False
        with self.truth_path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            lines = f.read().decode("ascii", "replace").splitlines()
        for line in reversed(lines[1:]):
            head = line.split(",", 1)[0]
            try:
                return float(head) >= t_s
            except ValueError:
                continue
        return False

    def wait_sim(self) -> list[TruthRow]:
        """Wait for the simulator's --duration to end; returns the ground truth up to it.

        Normally the simulator exits by itself, status 0. It has been seen (sim
        runner, under load) to keep running past its duration or to hang while
        exiting; the run is then judged on the rows up to the duration and the
        process is stopped (SIGTERM, then SIGKILL), so a stuck simulator cannot
        hang the suite. Test verdicts never depend on rows after the duration.
        """
        sim, duration_s = self.sim, self.duration_s
        assert sim is not None
        assert duration_s is not None
        self.wait_for(lambda: sim.poll() is not None or self._truth_reached(duration_s),
                      "simulator --duration", timeout_s=90.0)
        try:
            status = sim.wait(timeout=5.0)
            assert status == 0, (self.tmp / "sim.log").read_text()
        except subprocess.TimeoutExpired:
            self.sim_overran = True
            _terminate(sim)
        return [r for r in read_truth(self.truth_path) if r.t <= duration_s]

    def stop_daemon(self) -> tuple[int, float]:
        """SIGTERM the daemon; returns (exit status, real seconds it took to exit)."""
        assert self.daemon is not None
        began = time.monotonic()
        self.daemon.send_signal(signal.SIGTERM)
        try:
            status = self.daemon.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.daemon.kill()
            self.daemon.wait()
            pytest.fail("the daemon did not exit within 10 s of SIGTERM")
        return status, time.monotonic() - began

    def close(self) -> None:
        """Stop both processes."""
        for proc in (self.daemon, self.sim):
            _terminate(proc)


def _terminate(proc: subprocess.Popen[bytes] | None) -> None:
    """SIGTERM a child, then SIGKILL it after 5 s; reaps it."""
    if proc is not None and proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[Sitl]:
    """A simulator + daemon pair (started by the test), always stopped afterwards."""
    rig = Sitl(tmp_path)
    try:
        yield rig
    finally:
        rig.close()

