"""The fault matrix's measurements (issue 9 item 6), taken from the simulator's ground truth.

Every row of the matrix (tests/sitl/test_fault_matrix.py, and the rows other SITL
tests already cover) is measured the same way, here, from what the simulated rover
really did (its ground-truth log) and what the daemon decided (its run logs):

* stop distance and time: from the fault's start to the first physics step at which
  the true speed is below :data:`AT_REST_MPS`, and the true path length meanwhile;
  ``None`` when the rover did not stop before it was driven again (a fault too short
  to need a stop, or one the daemon cannot act on: a pulled cable leaves the last
  setpoint in force until the autopilot's own 3 s timeout);
* recovery time: from the fault's end (the link back, the pose thawed, the autopilot
  up again, the operator's engage) to the first step at which the rover is driven
  forward again (a commanded speed rising above :data:`DRIVEN_MPS`; a stop's ramp
  only falls, so the first rise is tracking, from rest or going on);
* commands over limit: commands the rover received, or the daemon logged, beyond the
  rover's limits (speed, yaw rate; and in the daemon's run log, a change per tick
  beyond the acceleration limits); must be 0;
* non-finite commands: NaN or infinite commands, at the rover or in the run log; must
  be 0.

``record`` keeps each row for the session; ``pytest --fault-matrix=PATH`` writes the
table (markdown) to PATH and the terminal summary prints it
(docs/RELIABILITY.md, "Fault matrix").

:class:`UdpTap` sits between the simulator and the daemon on a UDP link: it reads
the simulator's clock and pose from its frames (so a test can act at a simulated
time) and can send frames to the simulator as a ground station on that link would
(a mode change by the operator).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import select
import socket
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from neurotrack.service.config import load_config

from .conftest import TruthRow

LIMITS = load_config().limits
TICK_S = 1.0 / load_config().loop.rate_hz
AT_REST_MPS = 0.02  # a rover slower than this has stopped [m/s]
DRIVEN_MPS = 0.02  # a commanded speed above this, rising, is the rover driven again [m/s]
_EPS = 1e-5  # the run log's 6 significant digits, the wire's float32


@dataclass(frozen=True)
class FaultRow:
    """One measured row of the fault matrix (times in simulated seconds)."""

    row: str
    link: str
    fault_s: float
    back_s: float | None
    speed_at_fault_mps: float
    stop_distance_m: float | None
    stop_time_s: float | None
    recovery_s: float | None
    over_limit: int
    non_finite: int
    note: str = ""


ROWS: list[FaultRow] = []


def record(row: FaultRow) -> FaultRow:
    """Keep a measured row for the session's table."""
    ROWS.append(row)
    return row


def at(truth: Sequence[TruthRow], t_s: float) -> TruthRow:
    """The first physics step at or after ``t_s``."""
    return next(r for r in truth if r.t >= t_s)


def driven_again_s(truth: Sequence[TruthRow], after_s: float) -> float | None:
    """When, after ``after_s``, the rover is first driven by a fresh command: a
    commanded speed above DRIVEN_MPS that rises, or holds while the yaw rate changes.

    A command held by the autopilot (a pulled cable) does not change; a stop's ramp
    only lowers the speed; zeros are below DRIVEN_MPS: none of them counts.
    """
    previous: TruthRow | None = None
    for r in truth:
        if r.t >= after_s and previous is not None and r.v_cmd > DRIVEN_MPS:
            rises = r.v_cmd > previous.v_cmd + 1e-6
            steers = abs(r.v_cmd - previous.v_cmd) <= 1e-6 and r.w_cmd != previous.w_cmd
            if rises or steers:
                return r.t
        previous = r
    return None


def stop_after(truth: Sequence[TruthRow], fault_s: float,
               until_s: float | None) -> tuple[float, float] | None:
    """(stop time [s], stop distance [m]) after ``fault_s``, if the rover came to rest
    before ``until_s``."""
    distance = 0.0
    for a, b in itertools.pairwise(r for r in truth if r.t >= fault_s):
        if until_s is not None and a.t >= until_s:
            return None
        if abs(a.v) < AT_REST_MPS:
            return a.t - fault_s, distance
        distance += math.hypot(b.x - a.x, b.y - a.y)
    return None


def over_limits(truth: Sequence[TruthRow], runlogs: Sequence[Sequence[dict[str, str]]]) -> int:
    """Commands beyond the rover's limits, at the rover and in the daemon's run logs."""
    count = sum(1 for r in truth if abs(r.v_cmd) > LIMITS.max_speed_mps + _EPS
                or abs(r.w_cmd) > LIMITS.max_yaw_rate_rad_s + _EPS)
    for runlog in runlogs:
        count += sum(1 for r in runlog if abs(float(r["v_cmd"])) > LIMITS.max_speed_mps + _EPS
                     or abs(float(r["w_cmd"])) > LIMITS.max_yaw_rate_rad_s + _EPS)
        count += _steps_over_accel(runlog)
    return count


def _steps_over_accel(runlog: Sequence[dict[str, str]]) -> int:
    """Tick-to-tick changes of the command beyond the acceleration limits.

    Consecutive rows while the rover is commanded (tracking, stopping: every tick is
    logged), timed by their deadlines (t - jitter_s) in whole ticks.
    """
    moving = ("tracking", "stopping")
    count = 0
    for a, b in itertools.pairwise(runlog):
        if a["state"] not in moving or b["state"] not in moving:
            continue
        ta = float(a["t"]) - float(a["jitter_s"] or 0.0)
        tb = float(b["t"]) - float(b["jitter_s"] or 0.0)
        elapsed_s = max(1, round((tb - ta) / TICK_S)) * TICK_S
        dv = abs(float(b["v_cmd"]) - float(a["v_cmd"]))
        dw = abs(float(b["w_cmd"]) - float(a["w_cmd"]))
        if (dv > LIMITS.max_accel_mps2 * elapsed_s + _EPS
                or dw > LIMITS.max_yaw_accel_rad_s2 * elapsed_s + _EPS):
            count += 1
    return count


def non_finite(truth: Sequence[TruthRow], runlogs: Sequence[Sequence[dict[str, str]]]) -> int:
    """NaN or infinite commands at the rover and in the daemon's run logs."""
    count = sum(1 for r in truth if not (math.isfinite(r.v_cmd) and math.isfinite(r.w_cmd)))
    for runlog in runlogs:
        count += sum(1 for r in runlog
                     if not (math.isfinite(float(r["v_cmd"])) and math.isfinite(float(r["w_cmd"]))))
    return count


def measure(row: str, link: str, truth: Sequence[TruthRow],
            runlogs: Sequence[Sequence[dict[str, str]]], fault_s: float, back_s: float | None,
            note: str = "", *, speed_at_fault_mps: float | None = None,
            stops: bool = True) -> FaultRow:
    """Measure one row (see the module docstring) and record it.

    ``stops`` False: the fault has no stop to measure in ``truth`` (the rover was at
    rest already, or went away with the autopilot that simulated it).
    """
    resumed = driven_again_s(truth, back_s) if back_s is not None else None
    stop = stop_after(truth, fault_s, resumed) if stops else None
    return record(FaultRow(
        row=row, link=link, fault_s=fault_s, back_s=back_s,
        speed_at_fault_mps=(at(truth, fault_s).v if speed_at_fault_mps is None
                            else speed_at_fault_mps),
        stop_time_s=stop[0] if stop else None, stop_distance_m=stop[1] if stop else None,
        recovery_s=None if resumed is None or back_s is None else resumed - back_s,
        over_limit=over_limits(truth, runlogs), non_finite=non_finite(truth, runlogs),
        note=note))


def _cell(value: float | None, unit: str = "") -> str:
    return "-" if value is None else f"{value:.2f}{unit}"


def table(rows: Sequence[FaultRow] = ROWS) -> str:
    """The matrix as a markdown table."""
    lines = ["| row | link | v at fault | stop distance | stop time | recovery | "
             "over limit | non-finite | note |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r.row} | {r.link} | {r.speed_at_fault_mps:.2f} m/s | "
            f"{_cell(r.stop_distance_m, ' m')} | {_cell(r.stop_time_s, ' s')} | "
            f"{_cell(r.recovery_s, ' s')} | {r.over_limit} | {r.non_finite} | {r.note} |")
    return "\n".join(lines)


class UdpTap:
    """A UDP relay between the simulator (``udpout`` to :attr:`port`) and the daemon's
    ``udpin`` port, in a thread; reads the simulator's clock and pose on the way.

    :attr:`sim_clock_s` is the newest ``time_boot_ms`` of the simulator's pose
    frames [s] and :attr:`sim_enu` the newest LOCAL_POSITION_NED as ENU (x, y) [m].
    :meth:`to_sim` sends a frame to the simulator from the tap's address, as a ground
    station sharing the link would.
    """

    def __init__(self, daemon_port: int) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self._sim_side = _bound_udp()
        self._daemon_side = _bound_udp()
        self.port: int = self._sim_side.getsockname()[1]
        self._daemon = ("127.0.0.1", daemon_port)
        self._sim: tuple[str, int] | None = None
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.sim_clock_s: float | None = None
        self.sim_enu: tuple[float, float] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-tap", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        socks = [self._sim_side, self._daemon_side]
        while not self._stop.is_set():
            try:
                readable, _, _ = select.select(socks, [], [], 0.02)
            except (OSError, ValueError):
                return
            for sock in readable:
                for _ in range(256):
                    try:
                        data, addr = sock.recvfrom(65536)
                    except OSError:  # BlockingIOError: drained
                        break
                    if sock is self._sim_side:
                        self._sim = addr
                        self._read(data)
                        _send(self._daemon_side, data, self._daemon)
                    elif self._sim is not None:
                        _send(self._sim_side, data, self._sim)

    def _read(self, data: bytes) -> None:
        for msg in self._parser.parse_buffer(data) or ():
            kind = msg.get_type()
            if kind in ("LOCAL_POSITION_NED", "ATTITUDE"):
                self.sim_clock_s = msg.time_boot_ms / 1000.0
            if kind == "LOCAL_POSITION_NED":
                self.sim_enu = (msg.y, msg.x)

    def to_sim(self, frame: bytes) -> None:
        """Send ``frame`` to the simulator (dropped if it has not been heard yet)."""
        if self._sim is not None:
            _send(self._sim_side, frame, self._sim)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._sim_side.close()
        self._daemon_side.close()


def _bound_udp() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def _send(sock: socket.socket, data: bytes, addr: tuple[str, int]) -> None:
    with contextlib.suppress(OSError):
        sock.sendto(data, addr)
