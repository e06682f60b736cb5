"""A transparent TCP relay between the daemon and ArduPilot that records what the daemon sends.

The daemon connects to the relay instead of the SITL's SERIAL1; every byte is
passed on unchanged both ways, and the daemon-to-autopilot direction is also
parsed, so a test can judge what the daemon *sent* (setpoints, mode and arm
commands) on the wire, stamped with ArduPilot's clock (the observer's ``t_s``),
without asking the daemon. When either side closes (the SITL reboots, the
daemon is killed), the relay closes the other and accepts the daemon's next
connection, connecting upstream again.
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
    (NED, positive clockwise), as sent, at ArduPilot's time ``t_s``."""

    t_s: float
    vx: float
    yaw_rate: float
    type_mask: int
    frame: int


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG / COMMAND_INT from the daemon."""

    t_s: float
    command: int
    param1: float
    param2: float


@dataclass
class Wiretap:
    """Relay ``127.0.0.1:port`` -> ``127.0.0.1:upstream_port``; records the daemon's side."""

    upstream_port: int
    clock: Callable[[], float]
    setpoints: list[Setpoint] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    connections: int = 0

    def __post_init__(self) -> None:
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.setblocking(False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True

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
        pair: tuple[socket.socket, socket.socket] | None = None
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=0.1):
                    if key.data == "accept":
                        pair = self._accept(sel, pair)
                    elif pair is not None and not self._pump(key.fileobj, pair):  # type: ignore[arg-type]
                        self._drop(sel, pair)
                        pair = None
        finally:
            if pair is not None:
                self._drop(sel, pair)
            sel.close()

    def _accept(self, sel: selectors.BaseSelector,
                pair: tuple[socket.socket, socket.socket] | None
                ) -> tuple[socket.socket, socket.socket] | None:
        try:
            down, _ = self._listener.accept()
        except BlockingIOError:
            return pair
        if pair is not None:
            self._drop(sel, pair)
        try:
            up = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=2.0)
        except OSError:
            down.close()  # the SITL is not listening (rebooting): the daemon retries
            return None
        for sock in (down, up):
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sel.register(down, selectors.EVENT_READ, "down")
        sel.register(up, selectors.EVENT_READ, "up")
        self.connections += 1
        return down, up

    def _pump(self, sock: socket.socket, pair: tuple[socket.socket, socket.socket]) -> bool:
        down, up = pair
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return True
        except OSError:
            return False
        if not data:
            return False
        other = up if sock is down else down
        try:
            other.setblocking(True)
            other.sendall(data)
            other.setblocking(False)
        except OSError:
            return False
        if sock is down:
            self._record(data)
        return True

    def _drop(self, sel: selectors.BaseSelector, pair: tuple[socket.socket, socket.socket]) -> None:
        for sock in pair:
            with contextlib.suppress(KeyError, ValueError):
                sel.unregister(sock)
            sock.close()

    def _record(self, data: bytes) -> None:
        now = self.clock()
        for msg in self._parser.parse_buffer(data) or ():
            kind = msg.get_type()
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append(Setpoint(now, msg.vx, msg.yaw_rate, msg.type_mask,
                                               msg.coordinate_frame))
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.commands.append(Command(now, msg.command, msg.param1, msg.param2))

    def commands_of(self, command: int) -> list[Command]:
        return [c for c in list(self.commands) if c.command == command]
