"""A transparent TCP relay between the daemon and ArduPilot that records what the daemon sends.

The daemon connects to the relay instead of the SITL's SERIAL1; every byte is
passed on unchanged both ways. Both directions are parsed: what the daemon *sent*
(setpoints, mode and arm commands) and the autopilot's heartbeats on their way to
it, stamped with ArduPilot's clock (the observer's ``t_s``), so a test judges the
daemon on the wire without asking it.

It behaves like the serial line between a companion and its autopilot: the
daemon's side stays open while the SITL is down (before it boots, while it
reboots: its TCP port closes then) and the relay keeps trying the SITL's port;
what the daemon sends meanwhile is dropped, as on a line to a powered-off
autopilot. Only when the daemon closes its side is the upstream closed too.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A SET_POSITION_TARGET_LOCAL_NED from the daemon: vx [m/s], yaw_rate [rad/s]
    (NED, positive clockwise), as sent, at ArduPilot's time ``t_s``; ``sent_s`` is
    its own time_boot_ms, the daemon's clock when it was made [s]. ``t_s`` moves in
    steps of the observer's messages (tens of ms); rates of change of what was
    commanded are judged on ``sent_s``."""

    t_s: float
    vx: float
    yaw_rate: float
    type_mask: int
    frame: int
    sent_s: float


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG / COMMAND_INT from the daemon."""

    t_s: float
    command: int
    param1: float
    param2: float


@dataclass(frozen=True, slots=True)
class PassedHeartbeat:
    """An autopilot HEARTBEAT on its way to the daemon."""

    t_s: float
    custom_mode: int
    armed: bool


@dataclass
class Wiretap:
    """Relay ``127.0.0.1:port`` -> ``127.0.0.1:upstream_port``; records the daemon's side."""

    upstream_port: int
    clock: Callable[[], float]
    setpoints: list[Setpoint] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    heartbeats: list[PassedHeartbeat] = field(default_factory=list)  # autopilot -> daemon
    connections: int = 0  # from the daemon
    upstream_connects: int = 0  # to the SITL

    def __post_init__(self) -> None:
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.setblocking(False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self._up_parser = mavlink2.MAVLink(None)
        self._up_parser.robust_parsing = True
        self._down: socket.socket | None = None  # the daemon's connection
        self._up: socket.socket | None = None  # ours to the SITL's SERIAL1

    @property
    def port(self) -> int:
        port: int = self._listener.getsockname()[1]
        return port

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="wiretap", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._listener.close()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._listener, selectors.EVENT_READ, "accept")
        try:
            while not self._stop.is_set():
                if self._down is not None and self._up is None:
                    self._connect_upstream(sel)
                for key, _ in sel.select(timeout=0.02):
                    if key.data == "accept":
                        self._accept(sel)
                    else:
                        self._pump(sel, key.data)
        finally:
            self._close_side(sel, "down")
            self._close_side(sel, "up")
            sel.close()

    def _accept(self, sel: selectors.BaseSelector) -> None:
        try:
            down, _ = self._listener.accept()
        except BlockingIOError:
            return
        self._close_side(sel, "down")  # the daemon reconnected: a new line
        self._close_side(sel, "up")
        down.setblocking(False)
        down.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sel.register(down, selectors.EVENT_READ, "down")
        self._down = down
        self.connections += 1

    def _connect_upstream(self, sel: selectors.BaseSelector) -> None:
        """Try the SITL's port (it is closed while the SITL reboots); a failure is
        retried on the next pass, with the daemon's side held open meanwhile."""
        try:
            up = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=0.5)
        except OSError:
            return
        up.setblocking(False)
        up.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sel.register(up, selectors.EVENT_READ, "up")
        self._up = up
        self.upstream_connects += 1

    def _pump(self, sel: selectors.BaseSelector, side: str) -> None:
        sock = self._down if side == "down" else self._up
        if sock is None:
            return
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:  # the daemon left (drop both) or the SITL rebooted (hold the daemon)
            self._close_side(sel, side)
            if side == "down":
                self._close_side(sel, "up")
            return
        if side == "down":
            self._record(data)
            self._send(sel, "up", data)  # nowhere to go while the SITL is down: dropped
        else:
            self._record_upstream(data)
            self._send(sel, "down", data)

    def _send(self, sel: selectors.BaseSelector, side: str, data: bytes) -> None:
        sock = self._down if side == "down" else self._up
        if sock is None:
            return
        try:
            sock.setblocking(True)
            sock.sendall(data)
            sock.setblocking(False)
        except OSError:
            self._close_side(sel, side)

    def _close_side(self, sel: selectors.BaseSelector, side: str) -> None:
        sock = self._down if side == "down" else self._up
        if sock is None:
            return
        with contextlib.suppress(KeyError, ValueError):
            sel.unregister(sock)
        sock.close()
        if side == "down":
            self._down = None
        else:
            self._up = None

    def _record(self, data: bytes) -> None:
        now = self.clock()
        for msg in self._parser.parse_buffer(data) or ():
            kind = msg.get_type()
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append(Setpoint(now, msg.vx, msg.yaw_rate, msg.type_mask,
                                               msg.coordinate_frame, msg.time_boot_ms / 1e3))
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.commands.append(Command(now, msg.command, msg.param1, msg.param2))

    def _record_upstream(self, data: bytes) -> None:
        now = self.clock()
        for msg in self._up_parser.parse_buffer(data) or ():
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.heartbeats.append(PassedHeartbeat(now, msg.custom_mode,
                                                       bool(msg.base_mode & 128)))

    def commands_of(self, command: int) -> list[Command]:
        return [c for c in list(self.commands) if c.command == command]
