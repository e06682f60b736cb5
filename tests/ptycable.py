"""A serial "cable" for tests: a pseudo-terminal pair behind a device path that can vanish.

The daemon opens ``path`` (a symlink standing for ``/dev/ttyACM0``, in a temporary
folder under ``/dev/shm``: link URLs accept serial devices under ``/dev/`` only, and
``/dev/shm`` is the one place there any user may write); the test holds the other
end (the pty master). Pulling the
cable closes the master (the daemon's reads see end of file, as after a USB
autopilot drops off the bus) and removes the path; plugging it in creates a new
pty pair and points the path at it, as a re-enumerated device reappears.

:class:`CableRelay` bridges the cable to a UDP peer (the simulator sends
``udpout`` to the relay), so a whole SITL run can go over the "serial" link.
"""

from __future__ import annotations

import contextlib
import os
import pty
import select
import shutil
import socket
import tempfile
import threading
import tty
from collections.abc import Iterator
from pathlib import Path

DEVICE_ROOT = Path("/dev/shm")


@contextlib.contextmanager
def cable_folder() -> Iterator[Path]:
    """A fresh folder under /dev/shm for cable paths, removed afterwards."""
    folder = Path(tempfile.mkdtemp(prefix="neurotrack-cable-", dir=DEVICE_ROOT))
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def can_make_cables() -> bool:
    """True where the cable folder can be made (/dev/shm writable, ptys available)."""
    return DEVICE_ROOT.is_dir() and os.access(DEVICE_ROOT, os.W_OK) and os.path.exists(
        "/dev/ptmx")


class PtyCable:
    """A pty pair behind ``path``; :meth:`unplug` and :meth:`plug` pull and replace it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._master: int | None = None
        self.plugs = 0

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> None:
        """A new device appears at ``path`` (raw mode, like a serial port)."""
        master, slave = pty.openpty()
        tty.setraw(slave)  # no echo, no line editing: bytes in, bytes out
        name = os.ttyname(slave)
        os.close(slave)  # the settings stay with the pair while the master is open
        os.set_blocking(master, False)
        with self._lock:
            self._master = master
            tmp = self.path.with_name(self.path.name + ".new")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(name)
            tmp.replace(self.path)
            self.plugs += 1

    def unplug(self) -> None:
        """The device goes away: the reader sees end of file, the path disappears."""
        with self._lock:
            self.path.unlink(missing_ok=True)
            if self._master is not None:
                os.close(self._master)
                self._master = None

    def write(self, data: bytes) -> int:
        """Write to the device's peer side; bytes that do not fit (or no device) are lost."""
        with self._lock:
            if self._master is None:
                return 0
            try:
                return os.write(self._master, data)
            except OSError:  # EAGAIN: nobody reads; EIO: nobody has the device open
                return 0

    def read(self) -> bytes:
        """What the device's user wrote since the last read (b"" if nothing)."""
        with self._lock:
            if self._master is None:
                return b""
            try:
                return os.read(self._master, 65536)
            except OSError:  # EAGAIN, or EIO while nobody has the device open
                return b""

    def fileno(self) -> int | None:
        with self._lock:
            return self._master

    def close(self) -> None:
        self.unplug()


class CableRelay:
    """Bridges a :class:`PtyCable` to a UDP peer on 127.0.0.1, in a thread.

    The peer (the simulator, ``--mavlink udpout:127.0.0.1:<port>``) sends to
    :attr:`port`; the relay replies to where the peer's datagrams come from.
    Datagrams arriving while the cable is unplugged are lost, as bytes on a pulled
    cable are. The relay reads the peer's clock from what it sends, plugged or not
    (:attr:`peer_clock_s`: the newest ``time_boot_ms`` of its poses, in seconds), so
    a test can say when, on the simulator's clock, the cable was pulled or replaced.
    """

    def __init__(self, cable: PtyCable) -> None:
        self.cable = cable
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.setblocking(False)
        self.port: int = self._sock.getsockname()[1]
        self._peer: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cable-relay", daemon=True)
        self.to_device = 0
        self.from_device = 0
        self.peer_clock_s: float | None = None
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            fds: list[int] = [self._sock.fileno()]
            master = self.cable.fileno()
            if master is not None:
                fds.append(master)
            try:
                readable, _, _ = select.select(fds, [], [], 0.02)
            except (OSError, ValueError):  # the master was closed under us
                continue
            if self._sock.fileno() in readable:
                self._from_peer()
            if master is not None and master in readable:
                data = self.cable.read()
                if not data:  # EIO: nobody holds the device; do not spin on it
                    self._stop.wait(0.005)
                elif self._peer is not None:
                    self.from_device += len(data)
                    with contextlib.suppress(OSError):
                        self._sock.sendto(data, self._peer)

    def _from_peer(self) -> None:
        for _ in range(256):
            try:
                data, addr = self._sock.recvfrom(65536)
            except BlockingIOError:
                return
            except OSError:
                return
            self._peer = addr
            self._read_clock(data)
            self.to_device += self.cable.write(data)

    def _read_clock(self, data: bytes) -> None:
        for msg in self._parser.parse_buffer(data) or ():
            if msg.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE"):
                self.peer_clock_s = msg.time_boot_ms / 1000.0

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._sock.close()
