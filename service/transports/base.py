"""The transport interface: how the daemon meets a rover link.

One small async ABC, shaped like python-can's ``BusABC``: the base class does
the shared work (idempotent close, ``async with``, counters), and each backend
(``mavlink``, ``can``, ``memory``) fills in the hooks. Backends are chosen by a
config string through the lazy table in ``registry.py``.

A transport turns wire traffic into :data:`LinkEvent` values, all in ENU and SI
units (any frame conversion happens inside the backend, through
``neurotrack.frames``), and turns a :class:`~neurotrack.geometry.Command` into
a setpoint on the wire. It validates nothing about *plausibility* (that is the
safety layer's job) but it never hands out a non-finite pose: such samples are
counted as rejected and dropped at the edge.

Events::

    PoseSample       a new pose of the rover (ENU), stamped on the daemon clock
    VehicleStatus    mode / armed state of the vehicle (MAVLink heartbeat; CAN: link alive)
    GlobalOrigin     the autopilot's EKF origin (GPS_GLOBAL_ORIGIN), for global missions
    LinkNotice       a human-readable notice from the vehicle (reassembled STATUSTEXT)
"""

from __future__ import annotations

import abc
import types
from dataclasses import dataclass, field
from typing import Self

from neurotrack.geometry import Command, Pose


@dataclass(frozen=True, slots=True)
class PoseSample:
    """A pose received from the rover.

    Attributes:
        pose: the rover's pose (ENU, SI).
        stamp_s: daemon clock time at reception [s] (the clock the loop uses).
        source_time_s: the sender's own timestamp [s] (e.g. time_boot_ms), if any.
        speed_mps: ground speed the sender measured [m/s] (>= 0), if it sends one.
    """

    pose: Pose
    stamp_s: float
    source_time_s: float | None = None
    speed_mps: float | None = None


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """What the vehicle says about its mode.

    Attributes:
        guided: the vehicle is in the mode that accepts our setpoints (GUIDED).
        armed: the vehicle is armed.
        mode_name: human-readable mode ("GUIDED", "MANUAL", "HOLD", ...).
        stamp_s: daemon clock time at reception [s].
        custom_mode: the autopilot's mode number (HEARTBEAT.custom_mode), if it has one.
    """

    guided: bool
    armed: bool
    mode_name: str
    stamp_s: float
    custom_mode: int | None = None

    @property
    def engaged(self) -> bool:
        """True when setpoints would move the rover: GUIDED and armed."""
        return self.guided and self.armed


@dataclass(frozen=True, slots=True)
class GlobalOrigin:
    """The vehicle's local-frame origin (GPS_GLOBAL_ORIGIN) [deg, m]."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    stamp_s: float


@dataclass(frozen=True, slots=True)
class LinkNotice:
    """A text the vehicle sent (STATUSTEXT, reassembled from its chunks)."""

    text: str
    severity: int
    stamp_s: float


@dataclass(frozen=True, slots=True)
class VehicleSteering:
    """Whether the vehicle can turn in place, as its autopilot's parameters say.

    Attributes:
        kind: ``"car"`` (a steering servo: it cannot turn in place) or ``"skid"``.
        evidence: the parameters it was read from (``"SERVO1_FUNCTION=73"``).
        stamp_s: daemon clock time [s].
    """

    kind: str
    evidence: str
    stamp_s: float


LinkEvent = PoseSample | VehicleStatus | GlobalOrigin | LinkNotice | VehicleSteering


@dataclass(slots=True)
class TransportCounters:
    """Counters every transport keeps; exposed in telemetry and status."""

    poses_received: int = 0
    poses_rejected: int = 0  # non-finite, wrong source, bad CRC/counter, unsigned when signing
    commands_sent: int = 0
    send_errors: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def bump(self, name: str, by: int = 1) -> None:
        """Count a backend-specific event (e.g. ``crc_errors``)."""
        self.extra[name] = self.extra.get(name, 0) + by


class TransportError(Exception):
    """Base class of transport failures (see service/errors.py for the tree)."""


class Transport(abc.ABC):
    """A link to the rover. Use as ``async with transport: ...``.

    Subclasses implement ``_open``, ``_close``, ``_send`` and ``_recv``. The base
    makes ``close`` idempotent and safe to call after a failed ``open``.
    """

    def __init__(self) -> None:
        self.counters = TransportCounters()
        self._opened = False
        self._closed = False

    async def open(self, *, wait_for_peer: bool = True) -> None:
        """Bring the link up; by default returns once the rover has been heard from.

        Args:
            wait_for_peer: False returns as soon as the link is up (bound,
                connecting, or waiting for its device); the rover's arrival is then
                an event like any other (the daemon serves its ground-station
                endpoint and says what it waits for meanwhile).

        Raises:
            TransportError: the link cannot be opened.
        """
        if self._closed:
            raise TransportError("transport was closed; create a new one")
        if not self._opened:
            await self._open(wait_for_peer)
            self._opened = True

    @property
    def link_problem(self) -> str | None:
        """The link's last error while it is down ("connection refused"), else None."""
        return None

    async def close(self) -> None:
        """Release the link. Idempotent."""
        if self._closed:
            return
        self._closed = True
        await self._close()

    async def send(self, cmd: Command) -> None:
        """Send one velocity setpoint (ENU: v forward [m/s], w positive left [rad/s]).

        The caller guarantees a finite, limited command; the transport refuses a
        non-finite one anyway (ValueError), so nothing non-finite reaches a wire.
        """
        if not cmd.is_finite():
            raise ValueError(f"refusing to send a non-finite command {cmd}")
        try:
            await self._send(cmd)
        except OSError:
            self.counters.send_errors += 1
            raise
        self.counters.commands_sent += 1

    async def recv(self) -> LinkEvent:
        """Wait for the next event from the rover."""
        return await self._recv()

    async def engage(self) -> None:  # noqa: B027 - optional hook, deliberately not abstract
        """Ask the vehicle to accept setpoints (GUIDED + armed).

        The default does nothing: a link without modes (CAN) is engaged as long as
        it is alive. Backends with modes (MAVLink) override it.
        """

    @property
    def is_open(self) -> bool:
        """True between a successful open() and close()."""
        return self._opened and not self._closed

    async def __aenter__(self) -> Self:
        try:
            await self.open()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: types.TracebackType | None,
    ) -> None:
        await self.close()

    @abc.abstractmethod
    async def _open(self, wait_for_peer: bool) -> None: ...

    @abc.abstractmethod
    async def _close(self) -> None: ...

    @abc.abstractmethod
    async def _send(self, cmd: Command) -> None: ...

    @abc.abstractmethod
    async def _recv(self) -> LinkEvent: ...
