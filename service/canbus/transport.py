"""The CAN transport: pose frames in, velocity-command frames out, laid out by a DBC.

A CAN rover has no autopilot: a localisation node sends the pose as two frames
(``POSE_XY`` and ``POSE_THETA`` in ``deploy/rover.dbc``, paired by equal
rolling counter) and a motor controller takes ``VEL_CMD`` (v, w, enable). Every
frame carries a 4-bit rolling counter and a CRC-8 SAE J1850 over its id and
payload. Frame and signal names come from a
:class:`neurotrack.link.canframe.CanLayout`, checked against the DBC when the codec is
built; the frames are encoded and checked by the link layer, as in the simulator.

What is rejected (each rejected pose frame counts once in
``counters.poses_rejected``, plus one named counter in ``counters.extra``):

* ``crc_errors``       the CRC does not match (bit errors, a payload on the wrong id)
* ``counter_repeats``  the counter equals the previous one (stuck or replayed sender)
* ``malformed_frames`` wrong length, remote frame, signals that do not decode
* ``non_finite``       a decoded value is NaN or infinite (float signals in a custom DBC)
* ``unpaired_halves``  a pose half superseded before its partner arrived

``counter_gaps`` counts frames that arrived after lost ones; they are accepted.

Engagement on CAN means "the link is alive": while valid poses arrive the
transport reports ``VehicleStatus(guided=True, armed=True, mode_name="CAN")``
(with the first valid pose and then every ``status_interval_s``). ``open()``
returns on the first valid pose, which proves the link and is not queued:
``recv()`` yields the poses that arrive after ``open()``. ``enable`` in
``VEL_CMD`` is 1 while the daemon commands motion and 0 when it holds or stops
(a command of exactly zero), and the rover stops on its own when no valid
command arrives within its timeout.

The event loop meets python-can at one seam, :class:`can.Notifier` with the
loop: ``loop.add_reader`` on ``bus.fileno()`` where the bus has one
(socketcan, udp_multicast), otherwise a reader thread that only calls
``call_soon_threadsafe`` (the ``virtual`` interface). Either way every frame is
decoded on the loop thread.
"""

from __future__ import annotations

import asyncio
import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import can

from neurotrack.geometry import Command
from neurotrack.link.canframe import CanLayout, CanLayoutError
from neurotrack.link.clock import Clock, ScaledClock

from ..transports.base import LinkEvent, PoseSample, Transport, TransportError, VehicleStatus
from .codec import CanCodec

if TYPE_CHECKING:
    from ..config import Config

CAN_MODE_NAME: Final = "CAN"


@dataclass(frozen=True, slots=True)
class CanBusSettings:
    """Which python-can bus to open.

    Attributes:
        interface: python-can interface name (``socketcan`` on a rover, ``virtual``
            in-process, ``udp_multicast`` only inside a private network namespace).
        channel: interface channel (``can0``; a virtual channel name; a multicast group).
        bitrate: bit rate [bit/s] for interfaces that set it themselves, or None
            (socketcan takes it from ``ip link set can0 type can bitrate ...``).
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int | None = None


def check_multicast_is_private(interface: str, net_dir: str = "/sys/class/net") -> None:
    """Refuse ``udp_multicast`` unless this process's network namespace has only loopback.

    udp_multicast on a real network would put CAN traffic (pose, velocity
    commands) on the LAN; inside a private namespace it stays on ``lo``.

    Raises:
        TransportError: udp_multicast is asked for and a non-loopback device exists.
    """
    if interface != "udp_multicast":
        return
    devices = set(os.listdir(net_dir)) - {"lo"}
    if devices:
        raise TransportError(
            "refusing the udp_multicast CAN interface: this network namespace has "
            f"non-loopback devices ({', '.join(sorted(devices))}); run it only inside a "
            "private namespace (ip netns add X; ip netns exec X ...)"
        )


def open_bus(settings: CanBusSettings, accept: tuple[tuple[int, bool], ...] = ()) -> can.BusABC:
    """Open a python-can bus with acceptance filters for ``accept`` if given.

    Args:
        settings: interface, channel, bit rate.
        accept: ``(frame id, is extended)`` pairs to receive; empty: everything.

    Raises:
        TransportError: the interface is refused or cannot be opened.
    """
    check_multicast_is_private(settings.interface)
    filters: list[dict[str, Any]] | None = [
        {"can_id": frame_id, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
        for frame_id, ext in accept
    ] or None
    options: dict[str, Any] = {} if settings.bitrate is None else {"bitrate": settings.bitrate}
    try:
        return can.Bus(
            interface=settings.interface, channel=settings.channel, can_filters=filters, **options
        )
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise TransportError(
            f"cannot open CAN bus {settings.interface}:{settings.channel}: {exc}"
        ) from exc


class _Closed:
    """Queue sentinel: the transport closed while someone waited in recv()."""


_CLOSED: Final = _Closed()


class CanTransport(Transport):
    """A CAN link to a rover without an autopilot (see the module docstring).

    Args:
        bus: which bus to open.
        layout: frame and signal names (checked against the DBC at construction).
        clock: the daemon clock, for stamps and the status interval.
        open_timeout_s: how long ``open()`` waits for the first valid pose [s, real time];
            None waits for ever (as the MAVLink transport waits for a heartbeat).
        pair_window_s: longest gap between a pose's two frames [s, clock time].
        status_interval_s: how often the link-alive VehicleStatus is repeated [s, clock time].
        queue_size: events buffered for ``recv()``; the oldest is dropped when full.

    Raises:
        CanLayoutError: the DBC does not carry the layout.
    """

    def __init__(
        self,
        bus: CanBusSettings | None = None,
        *,
        layout: CanLayout | None = None,
        clock: Clock | None = None,
        open_timeout_s: float | None = None,
        pair_window_s: float = 0.2,
        status_interval_s: float = 1.0,
        queue_size: int = 64,
    ) -> None:
        super().__init__()
        if open_timeout_s is not None and not (
            math.isfinite(open_timeout_s) and open_timeout_s > 0.0
        ):
            raise ValueError(f"open_timeout_s must be a finite number > 0, got {open_timeout_s}")
        if not (math.isfinite(status_interval_s) and status_interval_s > 0.0):
            raise ValueError(
                f"status_interval_s must be a finite number > 0, got {status_interval_s}"
            )
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.bus_settings = bus or CanBusSettings()
        self.codec = CanCodec(layout or CanLayout(), self.counters, pair_window_s)
        self._clock: Clock = clock or ScaledClock()
        self._open_timeout_s = open_timeout_s
        self._status_interval_s = status_interval_s
        self._queue: asyncio.Queue[LinkEvent | _Closed] = asyncio.Queue(queue_size)
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._heard = asyncio.Event()
        self._last_status_s = -math.inf
        self._bus_error: Exception | None = None

    @classmethod
    def from_config(cls, config: Config, clock: Clock) -> CanTransport:
        """Build from the daemon config: ``link.url`` = ``can:INTERFACE:CHANNEL``, section ``can``.

        Raises:
            ConfigError: the DBC does not carry the configured frames and signals
                (every problem, keyed ``can.<setting>``).
        """
        from ..errors import ConfigError, ConfigProblem

        url = config.link_url
        section = config.can
        layout = CanLayout.from_names(section, section.dbc_path)
        bus = CanBusSettings(url.interface, url.channel, section.bitrate)
        try:
            return cls(bus, layout=layout, clock=clock)
        except CanLayoutError as exc:
            problems = [ConfigProblem(f"can.{key}", msg) for key, msg in exc.problems]
            raise ConfigError(problems) from exc

    async def _open(self, wait_for_peer: bool) -> None:
        xy = self.codec.pose_xy
        pose_frames = (xy, self.codec.pose_theta)
        self._bus = open_bus(
            self.bus_settings, tuple((f.frame_id, f.is_extended) for f in pose_frames)
        )
        listener = _FrameListener(self)
        # A short reader timeout keeps Notifier.stop() (which joins the thread) brief.
        self._notifier = can.Notifier(
            self._bus, [listener], timeout=0.05, loop=asyncio.get_running_loop()
        )
        if not wait_for_peer:
            return
        try:
            async with asyncio.timeout(self._open_timeout_s):
                await self._heard.wait()
        except TimeoutError:
            raise TransportError(
                f"no valid pose frames ({xy.name}+{self.codec.pose_theta.name}) on "
                f"{self.bus_settings.interface}:{self.bus_settings.channel} within "
                f"{self._open_timeout_s} s (counters: {self.counters})"
            ) from None
        if self._bus_error is not None:
            raise TransportError(f"CAN bus error: {self._bus_error}") from self._bus_error

    async def _close(self) -> None:
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
            self._notifier = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None
        self._put(_CLOSED)

    async def _send(self, cmd: Command) -> None:
        if self._bus is None or self._closed:
            raise TransportError("CAN transport is not open")
        frame = self.codec.command
        data = self.codec.encode_command(cmd)
        msg = can.Message(
            arbitration_id=frame.frame_id, is_extended_id=frame.is_extended, data=data
        )
        try:
            self._bus.send(msg, timeout=0.01)
        except can.CanError as exc:
            self.counters.send_errors += 1
            raise TransportError(f"cannot send {frame.name}: {exc}") from exc

    @property
    def bus(self) -> can.BusABC | None:
        """The open python-can bus (None before open() and after close())."""
        return self._bus

    async def _recv(self) -> LinkEvent:
        item = await self._queue.get()
        if isinstance(item, _Closed):
            self._put(_CLOSED)  # wake any other waiter too
            raise TransportError(f"CAN transport closed{self._error_suffix()}")
        return item

    def _error_suffix(self) -> str:
        return f" after a bus error: {self._bus_error}" if self._bus_error else ""

    def _put(self, item: LinkEvent | _Closed) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self.counters.bump("events_dropped")
        self._queue.put_nowait(item)

    def on_frame(self, msg: can.Message) -> None:
        """Handle one received frame (on the loop thread)."""
        if self._closed:
            return
        if msg.is_error_frame:
            self.counters.bump("bus_error_frames")
            return
        if msg.is_remote_frame or msg.is_fd:
            if msg.arbitration_id in self.codec.pose_frame_ids:
                self.counters.poses_rejected += 1
                self.counters.bump("malformed_frames")
            return
        now_s = self._clock.now()
        pose = self.codec.feed(msg.arbitration_id, msg.is_extended_id, bytes(msg.data), now_s)
        if pose is None:
            return
        if now_s - self._last_status_s >= self._status_interval_s:
            self._last_status_s = now_s
            status = VehicleStatus(guided=True, armed=True, mode_name=CAN_MODE_NAME, stamp_s=now_s)
            self._put(status)
        if not self._opened:
            # The pose that proves the link opens it; recv() yields the ones after open().
            self.counters.bump("poses_before_open")
            self._heard.set()
            return
        self.counters.poses_received += 1
        self._put(PoseSample(pose=pose, stamp_s=now_s))

    def on_bus_error(self, exc: Exception) -> None:
        """The reader failed: wake open() and recv() with the error."""
        self._bus_error = exc
        self._heard.set()
        self._put(_CLOSED)


class _FrameListener(can.Listener):
    """Forwards the Notifier's callbacks (always on the loop thread) to the transport."""

    def __init__(self, transport: CanTransport) -> None:
        self._transport = transport

    def on_message_received(self, msg: can.Message) -> None:
        self._transport.on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self._transport.on_bus_error(exc)

    def stop(self) -> None:
        """Nothing to flush."""
