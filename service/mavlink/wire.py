"""Byte pipes under a MAVLink link: UDP, TCP and serial, all on the asyncio loop.

Each wire delivers received bytes to ``on_bytes`` (called on the event loop) and
takes packed frames through a non-blocking ``write``. Sockets are asyncio
transports; a serial port is read with ``loop.add_reader`` on its fd (pyserial
opened with ``timeout=0``), so no thread and no blocking call meets the loop.
Frames that cannot go anywhere (no UDP peer yet, TCP disconnected, a full send
buffer) are dropped and counted: a MAVLink stream is periodic and a stale
setpoint is worse than a missing one.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import logging
import os
from collections import Counter, OrderedDict
from collections.abc import Callable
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


class Wire(abc.ABC):
    """A byte pipe for one MAVLink link."""

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str]):
        self.address = address
        self._on_bytes = on_bytes
        self._counters = counters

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

    def _drop(self, reason: str) -> None:
        self._counters["send_dropped"] += 1
        self._counters[f"send_dropped_{reason}"] += 1


def make_wire(address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str]) -> Wire:
    """The wire for a parsed address."""
    if address.scheme in {"udpin", "udpout"}:
        return UdpWire(address, on_bytes, counters)
    if address.scheme == "tcp":
        return TcpClientWire(address, on_bytes, counters)
    if address.scheme == "tcpin":
        return TcpServerWire(address, on_bytes, counters)
    return SerialWire(address, on_bytes, counters)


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

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str]):
        super().__init__(address, on_bytes, counters)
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

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str]):
        super().__init__(address, on_bytes, counters)
        self._stream: _Stream | None = None
        self._task: asyncio.Task[None] | None = None
        self._lost = asyncio.Event()

    async def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._keep_connected())

    async def _keep_connected(self) -> None:
        loop = asyncio.get_running_loop()
        a = self.address
        while True:
            self._lost.clear()
            try:
                _, stream = await loop.create_connection(
                    lambda: _Stream(self._on_bytes, lambda _s: self._lost.set()), a.host, a.port
                )
            except OSError as exc:
                self._counters["connect_failures"] += 1
                log.debug("tcp %s:%d: %s", a.host, a.port, exc)
                await asyncio.sleep(TCP_RECONNECT_S)
                continue
            self._stream = stream
            self._counters["connects"] += 1
            await self._lost.wait()
            self._stream = None
            await asyncio.sleep(TCP_RECONNECT_S)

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


class TcpServerWire(Wire):
    """tcpin:HOST:PORT: accepts any number of clients and writes to all of them."""

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str]):
        super().__init__(address, on_bytes, counters)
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
    """A serial port read through ``loop.add_reader`` on its file descriptor."""

    def __init__(self, address: LinkUrl, on_bytes: BytesCallback, counters: Counter[str]):
        super().__init__(address, on_bytes, counters)
        self._port: Any = None
        self._fd: int | None = None

    async def start(self) -> None:
        import serial  # pyserial; imported here so network-only installs never need it

        try:
            self._port = serial.Serial(
                self.address.device, self.address.baud, timeout=0, write_timeout=0
            )
        except serial.SerialException as exc:
            raise OSError(str(exc)) from exc
        self._fd = self._port.fileno()
        os.set_blocking(self._fd, False)
        asyncio.get_running_loop().add_reader(self._fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096) if self._fd is not None else b""
        except BlockingIOError:
            return
        except OSError as exc:
            self._counters["wire_errors"] += 1
            log.warning("serial %s: %s; closing", self.address.device, exc)
            self._stop_reading()
            return
        if not data:  # end of file: the device went away
            self._counters["wire_errors"] += 1
            self._stop_reading()
            return
        self._on_bytes(data, None)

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

    async def close(self) -> None:
        self._stop_reading()
        if self._port is not None:
            self._port.close()
            self._port = None
