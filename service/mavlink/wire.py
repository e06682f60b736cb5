"""Byte pipes under a MAVLink link: UDP, TCP and serial, all on the asyncio loop.

Each wire delivers received bytes to ``on_bytes`` (called on the event loop) and
takes packed frames through a non-blocking ``write``. Sockets are asyncio
transports; a serial port is read with ``loop.add_reader`` on its fd (pyserial
opened with ``timeout=0``), so no thread and no blocking call meets the loop.
Frames that cannot go anywhere (no UDP peer yet, TCP disconnected, a full send
buffer) are dropped and counted: a MAVLink stream is periodic and a stale
setpoint is worse than a missing one.

Links come back by themselves. A TCP client reconnects every ``TCP_RECONNECT_S``.
A serial port that reads end-of-file, EIO or ENXIO (a cable pulled, a USB
autopilot re-enumerating on reboot) is closed and reopened with a backoff from
``SERIAL_RETRY_MIN_S`` doubling to ``SERIAL_RETRY_MAX_S``, and at once when its
device path reappears (checked every ``SERIAL_RETRY_MIN_S``); a device absent at
start is waited for the same way. Each outage is logged when it starts and then
every ``OUTAGE_REPORT_S`` with the time it has lasted (:class:`Outage`), and the
wire's :attr:`Wire.problem` says what is wrong meanwhile.

A serial port is opened exclusively (``flock`` and ``TIOCEXCL``): a second daemon
on the same port gets :class:`PortBusyError` naming the port and the process
holding it, at once, instead of two programs sharing one autopilot link.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import errno
import logging
import os
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from neurotrack.link.urls import LinkUrl

log = logging.getLogger(__name__)

# Returns what the bytes held: NOTHING accepted, an ACCEPTED message, or one from a
# TRUSTED source (the configured autopilot, a signed sender): see UdpWire.
# The second argument is the sender's address (a UDP (host, port)), or None.
BytesCallback = Callable[[bytes, Any], int]
NOTHING, ACCEPTED, TRUSTED = 0, 1, 2

MAX_UDP_PEERS = 16  # a udpin link replies to at most this many trusted peers
MAX_UNTRUSTED_PEERS = 8  # ... and this many others; each table least recently heard out
MAX_WRITE_BUFFER_BYTES = 64 * 1024  # a TCP peer that stops reading loses frames, not memory
TCP_RECONNECT_S = 1.0  # delay between TCP connection attempts [s]
SERIAL_RETRY_MIN_S = 0.2  # first delay before reopening a serial port [s]
SERIAL_RETRY_MAX_S = 2.0  # the backoff doubles up to this [s]
OUTAGE_REPORT_S = 30.0  # an outage is logged when it starts, then this often [real s]
_BUSY_ERRNOS = frozenset({errno.EBUSY, errno.EWOULDBLOCK, errno.EAGAIN})


class Backoff:
    """Retry delays: ``first_s``, doubling up to ``max_s``; :meth:`reset` after a success."""

    def __init__(self, first_s: float = SERIAL_RETRY_MIN_S, max_s: float = SERIAL_RETRY_MAX_S):
        self.first_s = first_s
        self.max_s = max_s
        self._next = first_s

    def next_delay(self) -> float:
        """The delay before the next attempt [s]."""
        delay, self._next = self._next, min(2.0 * self._next, self.max_s)
        return delay

    def reset(self) -> None:
        """The link worked: start again from ``first_s``."""
        self._next = self.first_s


class PortBusyError(OSError):
    """A serial port another process holds (flock or TIOCEXCL)."""

    def __str__(self) -> str:
        return str(self.strerror)  # the message alone, not "[Errno 11] ..." before it


class Outage:
    """Logs one link outage: when it starts, then every ``OUTAGE_REPORT_S``, then its end.

    Args:
        what: the link, in words ("serial /dev/ttyACM0").
        clock: monotonic seconds (real time; a fake clock in tests).
    """

    def __init__(self, what: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.what = what
        self._clock = clock
        self.problem: str | None = None
        self._since: float | None = None
        self._reported_s = 0.0
        self._attempts = 0

    def failed(self, problem: str, retry: str) -> None:
        """An attempt failed with ``problem``; ``retry`` says what happens next."""
        now = self._clock()
        self._attempts += 1
        changed = problem != self.problem
        self.problem = problem
        if self._since is None:
            self._since, self._reported_s, self._attempts = now, now, 1
            log.warning("event=link_down link=%r problem=%r retry=%r", self.what, problem, retry)
        elif changed or now - self._reported_s >= OUTAGE_REPORT_S:
            self._reported_s = now
            log.warning("event=link_still_down link=%r problem=%r down_s=%.0f attempts=%d",
                        self.what, problem, now - self._since, self._attempts)

    def recovered(self, detail: str) -> None:
        """The link is up again (logged only if it was down)."""
        if self._since is not None:
            log.warning("event=link_up link=%r down_s=%.1f attempts=%d %s", self.what,
                        self._clock() - self._since, self._attempts, detail)
        self.problem = None
        self._since = None
        self._attempts = 0


class Wire(abc.ABC):
    """A byte pipe for one MAVLink link.

    Args:
        address: the endpoint.
        on_bytes: called with received bytes, on the event loop.
        counters: the link's counters (drops, errors, connects).
        speedup: clock seconds per real second (accelerated SITL): retry delays are
            in clock seconds, like every other timeout of the daemon.
    """

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str],
                 speedup: float = 1.0):
        self.address = address
        self._on_bytes = on_bytes
        self._counters = counters
        self._speedup = speedup

    async def _sleep(self, clock_s: float) -> None:
        await asyncio.sleep(clock_s / self._speedup)

    @abc.abstractmethod
    async def start(self) -> None:
        """Bind, connect or open the endpoint. Raises OSError/ValueError on failure."""

    @abc.abstractmethod
    def write(self, frame: bytes) -> None:
        """Send one packed frame without blocking (dropped and counted if impossible)."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the endpoint. Idempotent."""

    @property
    def local_port(self) -> int | None:
        """The local port bound, for network wires."""
        return None

    @property
    def problem(self) -> str | None:
        """Why the wire is down right now (None while it is up, or cannot tell)."""
        return None

    def _drop(self, reason: str) -> None:
        self._counters["send_dropped"] += 1
        self._counters[f"send_dropped_{reason}"] += 1


def make_wire(address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str],
              speedup: float = 1.0) -> Wire:
    """The wire for a parsed address."""
    kinds: dict[str, type[Wire]] = {"udpin": UdpWire, "udpout": UdpWire, "tcp": TcpClientWire,
                                    "tcpin": TcpServerWire}
    return kinds.get(address.scheme, SerialWire)(address, on_bytes, counters, speedup)


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, wire: UdpWire) -> None:
        self._wire = wire
        self.closed = asyncio.get_running_loop().create_future()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed.done():
            self.closed.set_result(None)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self._wire.received(data, addr)

    def error_received(self, exc: Exception) -> None:
        # e.g. ICMP port unreachable on udpout while the peer is not up yet
        self._wire._counters["wire_errors"] += 1


class UdpWire(Wire):
    """udpin (listen; reply to every peer heard) or udpout (send to one address).

    A udpin link replies to the peers it heard an accepted message from, in two
    tables, each least-recently-heard out (every accepted datagram refreshes its
    peer): trusted peers (a datagram held a message from a trusted source, see
    ``MavlinkLink(trusted=...)``) and the others. A stranger can only push other
    strangers out: 16 source ports sending valid heartbeats as sysid 200 no
    longer evict the autopilot (issue 10, finding 6).
    """

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str],
                 speedup: float = 1.0):
        super().__init__(address, on_bytes, counters, speedup)
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _Datagrams | None = None
        self._peers: dict[Any, None] = {}  # every reply address: trusted, then untrusted
        self._trusted: OrderedDict[Any, None] = OrderedDict()
        self._untrusted: OrderedDict[Any, None] = OrderedDict()

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        a = self.address
        if a.scheme == "udpin":
            local = (a.host or "0.0.0.0", a.port)
            self._transport, self._protocol = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self), local_addr=local
            )
        else:
            self._transport, self._protocol = await loop.create_datagram_endpoint(
                lambda: _Datagrams(self), remote_addr=(a.host, a.port)
            )

    def received(self, data: bytes, addr: Any) -> None:
        # A peer stays a reply address only if it sent something we accept (with
        # signing: something correctly signed), so strangers get nothing back. It is
        # added before dispatch, so a handler's immediate reply to its first message
        # (a MISSION_REQUEST answering a MISSION_COUNT) reaches it.
        if self.address.scheme != "udpin":
            self._on_bytes(data, addr)
            return
        new = addr not in self._peers
        if new:
            self._peers[addr] = None
        level = self._on_bytes(data, addr)
        if level == NOTHING:
            if new:
                self._peers.pop(addr, None)
            return
        if level == TRUSTED:
            self._untrusted.pop(addr, None)
            self._refresh(self._trusted, addr, MAX_UDP_PEERS)
        elif addr not in self._trusted:
            self._refresh(self._untrusted, addr, MAX_UNTRUSTED_PEERS)
        self._peers = dict.fromkeys([*self._trusted, *self._untrusted])

    @staticmethod
    def _refresh(table: OrderedDict[Any, None], addr: Any, limit: int) -> None:
        table[addr] = None
        table.move_to_end(addr)
        while len(table) > limit:
            table.popitem(last=False)

    @property
    def peers(self) -> tuple[Any, ...]:
        """The reply addresses (udpin), trusted first."""
        return tuple(self._peers)

    def write_to(self, frame: bytes, addr: Any) -> None:
        """Send one frame to one peer only (a reply to the datagram that came from it)."""
        if self._transport is None or self._transport.is_closing():
            self._drop("closed")
        elif self.address.scheme == "udpout" or addr not in self._peers:
            self.write(frame)
        else:
            self._transport.sendto(frame, addr)

    def write(self, frame: bytes) -> None:
        if self._transport is None or self._transport.is_closing():
            self._drop("closed")
        elif self.address.scheme == "udpout":
            self._transport.sendto(frame)
        elif not self._peers:
            self._drop("no_peer")
        else:
            for peer in self._peers:
                self._transport.sendto(frame, peer)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._protocol is not None:
            # the socket is released on the next loop iteration; wait for it
            await asyncio.wait_for(asyncio.shield(self._protocol.closed), 5.0)
            self._protocol = None

    @property
    def local_port(self) -> int | None:
        if self._transport is None:
            return None
        port: int = self._transport.get_extra_info("sockname")[1]
        return port


class _Stream(asyncio.Protocol):
    def __init__(self, on_bytes: BytesCallback, on_lost: Callable[[_Stream], None]) -> None:
        self._on_bytes = on_bytes
        self._on_lost = on_lost
        self.transport: asyncio.Transport | None = None
        self.closed = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        self._on_bytes(data, None)

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None
        if not self.closed.done():
            self.closed.set_result(None)
        self._on_lost(self)

    async def close(self) -> None:
        """Close the connection and wait until its socket is released."""
        if self.transport is not None:
            self.transport.close()
        await asyncio.wait_for(asyncio.shield(self.closed), 5.0)


def _stream_write(stream: _Stream, frame: bytes, wire: Wire) -> None:
    transport = stream.transport
    if transport is None or transport.is_closing():
        wire._drop("disconnected")
    elif transport.get_write_buffer_size() > MAX_WRITE_BUFFER_BYTES:
        wire._drop("backlog")
    else:
        transport.write(frame)


class TcpClientWire(Wire):
    """tcp:HOST:PORT, reconnecting every ``TCP_RECONNECT_S`` while the link is open."""

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str],
                 speedup: float = 1.0):
        super().__init__(address, on_bytes, counters, speedup)
        self._stream: _Stream | None = None
        self._task: asyncio.Task[None] | None = None
        self._lost = asyncio.Event()
        self._outage = Outage(f"tcp:{address.host}:{address.port}")
        self._outage.problem = "not connected yet"

    async def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._keep_connected())

    @property
    def problem(self) -> str | None:
        return self._outage.problem

    async def _keep_connected(self) -> None:
        loop = asyncio.get_running_loop()
        a = self.address
        retry = f"reconnecting every {TCP_RECONNECT_S:g} s"
        while True:
            self._lost.clear()
            try:
                _, stream = await loop.create_connection(
                    lambda: _Stream(self._on_bytes, lambda _s: self._lost.set()), a.host, a.port
                )
            except OSError as exc:
                self._counters["connect_failures"] += 1
                self._outage.failed(_describe(exc), retry)
                await self._sleep(TCP_RECONNECT_S)
                continue
            self._stream = stream
            self._counters["connects"] += 1
            self._outage.recovered("connected")
            await self._lost.wait()
            self._stream = None
            self._outage.failed("connection closed by the peer", retry)
            await self._sleep(TCP_RECONNECT_S)

    def write(self, frame: bytes) -> None:
        if self._stream is None:
            self._drop("disconnected")
        else:
            _stream_write(self._stream, frame, self)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._stream is not None:
            await self._stream.close()
        self._stream = None


def _describe(exc: OSError) -> str:
    """An OSError in a few lower-case words ("connection refused")."""
    if exc.errno is not None:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__


class TcpServerWire(Wire):
    """tcpin:HOST:PORT: accepts any number of clients and writes to all of them."""

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str],
                 speedup: float = 1.0):
        super().__init__(address, on_bytes, counters, speedup)
        self._server: asyncio.Server | None = None
        self._clients: list[_Stream] = []

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(
            self._new_client, self.address.host or "0.0.0.0", self.address.port
        )

    def _new_client(self) -> _Stream:
        stream = _Stream(self._on_bytes, self._clients.remove)
        self._clients.append(stream)
        return stream

    def write(self, frame: bytes) -> None:
        if not self._clients:
            self._drop("no_peer")
        for client in list(self._clients):
            _stream_write(client, frame, self)

    async def close(self) -> None:
        for client in list(self._clients):
            await client.close()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None

    @property
    def local_port(self) -> int | None:
        if self._server is None or not self._server.sockets:
            return None
        port: int = self._server.sockets[0].getsockname()[1]
        return port


class SerialWire(Wire):
    """A serial port read through ``loop.add_reader``, reopened whenever it goes away.

    Opened exclusively (``flock``, as pyserial's ``exclusive=True``, then
    ``TIOCEXCL``). :meth:`start` makes the first attempt itself: a port another
    process holds raises :class:`PortBusyError` (the daemon exits at once);
    anything else (the device absent, not yet permitted) is retried in the
    background (module docstring).
    """

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str],
                 speedup: float = 1.0):
        super().__init__(address, on_bytes, counters, speedup)
        self._port: Any = None
        self._fd: int | None = None
        self._task: asyncio.Task[None] | None = None
        self._lost = asyncio.Event()
        self._heard = False  # bytes arrived since the last open (resets the backoff)
        self._outage = Outage(f"serial {address.device}")

    @property
    def problem(self) -> str | None:
        return self._outage.problem

    async def start(self) -> None:
        self._try_open(at_start=True)  # if it fails, waited for like a port that goes away
        self._task = asyncio.get_running_loop().create_task(self._keep_open())

    def _try_open(self, at_start: bool = False) -> bool:
        """One attempt to open the port; True if it is open now."""
        import serial  # pyserial; imported here so network-only installs never need it

        device = self.address.device
        try:
            port = serial.Serial(device, self.address.baud, timeout=0, write_timeout=0,
                                 exclusive=True)
        except serial.SerialException as exc:
            code = exc.errno if isinstance(exc.errno, int) else None
            if code in _BUSY_ERRNOS:
                busy = PortBusyError(code, _busy_message(device))
                if at_start:
                    raise busy from exc
                self._outage.failed(str(busy), "retrying")
                return False
            problem = _serial_problem(device, code, exc)
            self._outage.failed(problem, f"retrying every {SERIAL_RETRY_MIN_S:g}-"
                                         f"{SERIAL_RETRY_MAX_S:g} s and when the device appears")
            self._counters["open_failures"] += 1
            return False
        fd = port.fileno()
        _set_tiocexcl(fd)
        os.set_blocking(fd, False)
        self._port, self._fd, self._heard = port, fd, False
        self._lost.clear()
        asyncio.get_running_loop().add_reader(fd, self._readable)
        self._counters["connects"] += 1
        self._outage.recovered(f"open at {self.address.baud} baud")
        return True

    async def _keep_open(self) -> None:
        backoff = Backoff()
        while True:
            if self._fd is not None:
                await self._lost.wait()
                if self._heard:  # it worked for a while: a fresh outage
                    backoff.reset()
                self._close_port()
            await self._wait_for_device(backoff.next_delay())
            self._try_open()

    async def _wait_for_device(self, delay_s: float) -> None:
        """Sleep ``delay_s``, but return early if the device path appears meanwhile."""
        path = Path(self.address.device)
        absent = not path.exists()
        end = time.monotonic() + delay_s / self._speedup
        while (left := end - time.monotonic()) > 0.0:
            await asyncio.sleep(min(left, SERIAL_RETRY_MIN_S / self._speedup))
            if absent and path.exists():
                return

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096) if self._fd is not None else b""
        except BlockingIOError:
            return
        except OSError as exc:  # EIO, ENXIO: the device went away under us
            self._went_away(_describe(exc))
            return
        if not data:  # end of file: the device went away
            self._went_away("end of file")
            return
        self._heard = True
        self._on_bytes(data, None)

    def _went_away(self, problem: str) -> None:
        self._counters["wire_errors"] += 1
        self._stop_reading()
        self._outage.failed(f"{problem}; device gone?", "reopening")
        self._lost.set()

    def write(self, frame: bytes) -> None:
        if self._fd is None:
            self._drop("closed")
            return
        try:
            written = os.write(self._fd, frame)
        except BlockingIOError:
            self._drop("backlog")
            return
        except OSError:
            self._counters["send_errors"] += 1
            return
        if written != len(frame):
            self._counters["send_partial"] += 1

    def _stop_reading(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._fd)
            self._fd = None

    def _close_port(self) -> None:
        self._stop_reading()
        if self._port is not None:
            with contextlib.suppress(Exception):  # a vanished device may fail to close cleanly
                self._port.close()
            self._port = None

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self._close_port()


def _set_tiocexcl(fd: int) -> None:
    """Keep other (non-root) programs from opening the port while we hold it."""
    import fcntl
    import termios

    with contextlib.suppress(OSError):  # not every device supports it
        fcntl.ioctl(fd, termios.TIOCEXCL)


def _serial_problem(device: str, code: int | None, exc: Exception) -> str:
    if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        return f"device {device} absent"
    if code == errno.EACCES:
        return f"permission denied on {device} (is the user in the dialout group?)"
    return str(exc)


def _busy_message(device: str) -> str:
    holder = port_holder(device)
    who = f"pid {holder[0]} ({holder[1]})" if holder is not None else "another process"
    return (f"serial port {device} is in use by {who}: two programs cannot share one "
            "autopilot link (stop the other one, or give this daemon its own port)")


def port_holder(device: str, proc: Path = Path("/proc")) -> tuple[int, str] | None:
    """The (pid, command line) of the process holding ``device``, if one can be seen.

    The flock holder from ``/proc/locks`` first (exactly the process that locked
    the port, as this daemon does), else any process with the device open.
    """
    try:
        st = os.stat(device)
    except OSError:
        return None
    pid = _flock_holder(st.st_dev, st.st_ino, proc / "locks")
    if pid is None and st.st_rdev:
        pid = next((int(p.name) for p in _processes(proc) if _has_open(p, st.st_rdev)), None)
    if pid is None:
        return None
    try:
        cmdline = (proc / str(pid) / "cmdline").read_bytes()
    except OSError:
        cmdline = b""
    return pid, cmdline.replace(b"\0", b" ").decode(errors="replace").strip() or "?"


def _flock_holder(dev: int, ino: int, locks: Path) -> int | None:
    """The pid of an FLOCK on (dev, ino) in /proc/locks (``1: FLOCK ADVISORY WRITE pid
    maj:min:ino 0 EOF``, maj and min in hex)."""
    try:
        lines = locks.read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if len(fields) < 6 or fields[1] != "FLOCK" or not fields[4].isdigit():
            continue
        where = fields[5].split(":")
        with contextlib.suppress(ValueError):
            if (len(where) == 3 and os.makedev(int(where[0], 16), int(where[1], 16)) == dev
                    and int(where[2]) == ino):
                return int(fields[4])
    return None


def _processes(proc: Path) -> list[Path]:
    try:
        return [p for p in proc.iterdir() if p.name.isdigit()]
    except OSError:
        return []


def _has_open(process: Path, rdev: int) -> bool:
    try:
        fds = list((process / "fd").iterdir())
    except OSError:  # gone, or not ours to see
        return False
    for fd in fds:
        with contextlib.suppress(OSError):
            if fd.stat().st_rdev == rdev:
                return True
    return False
