"""An in-memory transport, like python-can's ``virtual`` interface.

The daemon side is :class:`MemoryTransport`; the vehicle side is a
:class:`MemoryVehicle` that a test (or an in-process demo) uses to inject pose
samples and vehicle status and to read the commands the daemon sent. Both meet
in a named :class:`MemoryChannel` (``link.url: memory:NAME``), so a daemon built
from a config alone can be reached by a test that knows the name.

Everything stays on one event loop; queues are bounded (a slow daemon loses the
oldest events, as a real link would, instead of growing without limit).
"""

from __future__ import annotations

import asyncio
import weakref
from collections import deque
from typing import TYPE_CHECKING

from neurotrack.geometry import Command, Pose

from .base import GlobalOrigin, LinkEvent, LinkNotice, PoseSample, Transport, VehicleStatus

if TYPE_CHECKING:
    from neurotrack.link.clock import Clock

    from ..config import Config

_EVENT_QUEUE_LEN = 1024
_COMMAND_LOG_LEN = 100_000


class MemoryChannel:
    """The shared medium between one daemon and one test vehicle."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.events: deque[LinkEvent] = deque(maxlen=_EVENT_QUEUE_LEN)
        self.commands: deque[tuple[float, Command]] = deque(maxlen=_COMMAND_LOG_LEN)
        self.engage_requests = 0
        self._wakeup: asyncio.Event | None = None

    def wakeup(self) -> asyncio.Event:
        """The event the receiving side waits on (created on the running loop)."""
        if self._wakeup is None:
            self._wakeup = asyncio.Event()
        return self._wakeup


_CHANNELS: weakref.WeakValueDictionary[str, MemoryChannel] = weakref.WeakValueDictionary()


def channel(name: str) -> MemoryChannel:
    """The channel called ``name`` (created on first use; lives while referenced)."""
    found = _CHANNELS.get(name)
    if found is None:
        found = MemoryChannel(name)
        _CHANNELS[name] = found
    return found


class MemoryVehicle:
    """The vehicle end of a memory channel (for tests).

    Args:
        name: the channel name (the daemon's ``memory:NAME``).
        clock: stamps injected events with the daemon's clock.
    """

    def __init__(self, name: str, clock: Clock) -> None:
        self.channel = channel(name)
        self.clock = clock

    def _push(self, event: LinkEvent) -> None:
        self.channel.events.append(event)
        self.channel.wakeup().set()

    def send_pose(self, pose: Pose, stamp_s: float | None = None) -> None:
        """Deliver a pose sample (stamped now unless ``stamp_s`` is given)."""
        stamp = self.clock.now() if stamp_s is None else stamp_s
        self._push(PoseSample(pose, stamp))

    def send_status(self, *, guided: bool, armed: bool, mode_name: str | None = None,
                    custom_mode: int | None = None) -> None:
        """Deliver a vehicle status (a heartbeat)."""
        name = mode_name or ("GUIDED" if guided else "MANUAL")
        self._push(VehicleStatus(guided, armed, name, self.clock.now(), custom_mode))

    def send_origin(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> None:
        """Deliver the vehicle's global origin."""
        self._push(GlobalOrigin(lat_deg, lon_deg, alt_m, self.clock.now()))

    def send_notice(self, text: str, severity: int = 6) -> None:
        """Deliver a text from the vehicle."""
        self._push(LinkNotice(text, severity, self.clock.now()))

    @property
    def commands(self) -> list[tuple[float, Command]]:
        """(daemon clock time [s], command) for every command sent so far."""
        return list(self.channel.commands)

    @property
    def last_command(self) -> Command | None:
        """The most recent command, or None."""
        return self.channel.commands[-1][1] if self.channel.commands else None


class MemoryTransport(Transport):
    """The daemon end of a memory channel.

    Args:
        name: channel name.
        clock: stamps the commands it records.
    """

    def __init__(self, name: str, clock: Clock) -> None:
        super().__init__()
        self.channel = channel(name)
        self.clock = clock

    @classmethod
    def from_config(cls, config: Config, clock: Clock) -> MemoryTransport:
        """Build from ``link.url: memory:NAME`` (registry hook)."""
        return cls(config.link_url.channel, clock)

    async def _open(self, wait_for_peer: bool) -> None:
        self.channel.wakeup()

    async def _close(self) -> None:
        self.channel.wakeup().set()  # release a pending recv

    async def _send(self, cmd: Command) -> None:
        self.channel.commands.append((self.clock.now(), cmd))

    async def _recv(self) -> LinkEvent:
        wakeup = self.channel.wakeup()
        while not self.channel.events:
            if self._closed:
                raise EOFError("memory transport closed")
            wakeup.clear()
            await wakeup.wait()
        event = self.channel.events.popleft()
        if isinstance(event, PoseSample):
            if not event.pose.is_finite():
                self.counters.poses_rejected += 1
                return await self._recv()
            self.counters.poses_received += 1
        return event

    async def engage(self) -> None:
        """Count the request (a test can answer it with send_status)."""
        self.channel.engage_requests += 1
