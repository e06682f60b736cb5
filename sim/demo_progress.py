"""The demo's view of the daemon: its NAMED_VALUE_FLOAT telemetry and a live status line.

A :class:`TelemetryWatcher` is a small MAVLink client on the daemon's ground-station
link (the same link ``neurotrack upload`` and ``neurotrack status`` use). It sends a
HEARTBEAT each second, so the daemon, which answers every address it hears from,
streams its telemetry to it, and it keeps the newest value of each ``NT_*`` name
(docs/ARCHITECTURE.md) plus any STATUSTEXT the daemon sends.

:func:`status_line` renders those values as one line with a progress bar.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # MAVLINK20 must be set before this import

DAEMON_SYSTEM = 1
DAEMON_COMPONENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
WATCHER_SYSTEM = 255  # a ground station
WATCHER_COMPONENT = 25  # MAV_COMP_ID_USER1: not the upload client's 190
HEARTBEAT_PERIOD_S = 1.0

STATE_NAMES = {0: "idle", 1: "tracking", 2: "stopping", 3: "holding", 4: "waiting"}
STATE_TRACKING = 1
STATE_HOLDING = 3
STATE_IDLE = 0


@dataclass(frozen=True)
class Telemetry:
    """The newest telemetry of the daemon.

    Attributes:
        values: newest value per NAMED_VALUE_FLOAT name (NT_STATE, NT_PROG, ...).
        texts: every STATUSTEXT received so far, oldest first.
        last_heard_s: monotonic time of the last message from the daemon [s], or None.
        seen_tracking: NT_STATE has been 1 (tracking) at least once.
    """

    values: dict[str, float]
    texts: tuple[str, ...]
    last_heard_s: float | None
    seen_tracking: bool

    def get(self, name: str) -> float | None:
        """A value by name, or None if it has not arrived (or is not finite)."""
        value = self.values.get(name)
        return value if value is not None and math.isfinite(value) else None

    @property
    def state_name(self) -> str:
        """NT_STATE as a word ("tracking", ...), "?" before the first report."""
        state = self.get("NT_STATE")
        return "?" if state is None else STATE_NAMES.get(round(state), f"state {state:g}")

    @property
    def mission_done(self) -> bool:
        """The daemon tracked, reports progress 1 and has come to rest (holding or idle)."""
        progress = self.get("NT_PROG")
        state = self.get("NT_STATE")
        return (
            self.seen_tracking
            and progress is not None and progress >= 1.0 - 1e-6
            and state is not None and round(state) in {STATE_HOLDING, STATE_IDLE}
        )


class TelemetryWatcher:
    """Listens to the daemon's ground-station link.

    Args:
        url: pymavlink URL of the daemon's GCS endpoint (``udpout:127.0.0.1:PORT``).
    """

    def __init__(self, url: str) -> None:
        self.url = url
        self._conn: Any = None
        self._values: dict[str, float] = {}
        self._texts: list[str] = []
        self._last_heard_s: float | None = None
        self._seen_tracking = False
        self._next_heartbeat_s = 0.0

    def open(self) -> None:
        """Open the socket (non-blocking; nothing is sent until :meth:`poll`)."""
        self._conn = mavutil.mavlink_connection(
            self.url, source_system=WATCHER_SYSTEM, source_component=WATCHER_COMPONENT,
            autoreconnect=True,
        )

    @property
    def local_port(self) -> int:
        """The UDP port the watcher listens on (the daemon replies to it)."""
        if self._conn is None:
            raise RuntimeError("TelemetryWatcher is not open")
        port: int = self._conn.port.getsockname()[1]
        return port

    def close(self) -> None:
        """Close the socket. Idempotent."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def poll(self, max_messages: int = 500) -> list[str]:
        """Send a heartbeat if one is due, drain what arrived; returns new STATUSTEXTs."""
        if self._conn is None:
            raise RuntimeError("TelemetryWatcher.poll() before open()")
        now = time.monotonic()
        if now >= self._next_heartbeat_s:
            self._heartbeat()
            self._next_heartbeat_s = now + HEARTBEAT_PERIOD_S
        new_texts: list[str] = []
        for _ in range(max_messages):
            msg = self._conn.recv_msg()
            if msg is None:
                break
            text = self._handle(msg, now)
            if text is not None:
                new_texts.append(text)
        return new_texts

    def _heartbeat(self) -> None:
        mav = self._conn.mav
        # OSError: the daemon is not bound yet (ECONNREFUSED on loopback); retried next second.
        with contextlib.suppress(OSError):
            mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )

    def _handle(self, msg: Any, now: float) -> str | None:
        if msg.get_srcSystem() != DAEMON_SYSTEM or msg.get_srcComponent() != DAEMON_COMPONENT:
            return None
        self._last_heard_s = now
        kind = msg.get_type()
        if kind == "NAMED_VALUE_FLOAT":
            name = str(msg.name).rstrip("\x00")
            self._values[name] = float(msg.value)
            if name == "NT_STATE" and round(msg.value) == STATE_TRACKING:
                self._seen_tracking = True
        elif kind == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00")
            self._texts.append(text)
            return text
        return None

    def snapshot(self) -> Telemetry:
        """The newest telemetry, as an immutable value."""
        return Telemetry(
            values=dict(self._values), texts=tuple(self._texts),
            last_heard_s=self._last_heard_s, seen_tracking=self._seen_tracking,
        )


def progress_bar(fraction: float | None, width: int = 24) -> str:
    """``[#########-------]`` for a fraction in [0, 1] (clamped; None draws an empty bar)."""
    frac = 0.0 if fraction is None else min(max(fraction, 0.0), 1.0)
    filled = round(frac * width)
    return "[" + "#" * filled + "-" * (width - filled) + "]"


def _fmt(value: float | None, spec: str, unit: str = "") -> str:
    return "  -  " if value is None else f"{value:{spec}}{unit}"


def status_line(telemetry: Telemetry, elapsed_s: float, waypoints: int) -> str:
    """One line: bar, percent, current item, state, cross-track error, loop rate, wall time.

    The item is NT_WP, the mission seq as the daemon and ground stations count it, out
    of the last one's (the demo's mission has no home item: seqs 0 .. waypoints - 1).
    """
    progress = telemetry.get("NT_PROG")
    wp = telemetry.get("NT_WP")
    percent = "  -%" if progress is None else f"{100.0 * min(max(progress, 0.0), 1.0):3.0f}%"
    wp_text = "-" if wp is None else str(round(wp))
    return (
        f"{progress_bar(progress)} {percent}  item {wp_text}/{max(waypoints - 1, 0)}  "
        f"{telemetry.state_name:<8}  xtrack {_fmt(telemetry.get('NT_XTRACK'), '5.2f', ' m')}  "
        f"loop {_fmt(telemetry.get('NT_RATE'), '4.0f', ' Hz')}  {elapsed_s:5.1f} s"
    )
