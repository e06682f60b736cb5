"""Choosing a transport backend by name, and the link-URL spelling behind it.

A lazy table, as in python-can's ``can/interfaces/__init__.py``: a backend's
module is imported only when it is used, so a MAVLink rover never imports
cantools and a CAN rover never imports pymavlink.

Link URLs (``link.url`` in the config, ``--link`` on the command line)::

    udpin:HOST:PORT          MAVLink, listen on HOST:PORT (reply to every peer heard)
    udpout:HOST:PORT         MAVLink, send to HOST:PORT
    tcp:HOST:PORT            MAVLink, connect to HOST:PORT
    tcpin:HOST:PORT          MAVLink, accept one connection on HOST:PORT
    /dev/ttyACM0,57600       MAVLink over a serial port (pymavlink's spelling)
    serial:/dev/ttyACM0:57600   the same, spelled as a URL
    can:INTERFACE:CHANNEL    CAN through python-can: can:socketcan:can0,
                             can:virtual:ch0 (one process), can:udp_multicast:239.0.0.1
    memory:NAME              in-process test backend (tests and the memory daemon)

The backend name is the URL's kind: ``mavlink``, ``can`` or ``memory``.
"""

from __future__ import annotations

import importlib
import ipaddress
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, TransportUnavailable

if TYPE_CHECKING:
    from neurotrack.link.clock import Clock

    from ..config import Config
    from .base import Transport

# backend name -> (module, class). Modules are imported on first use only.
BACKENDS: dict[str, tuple[str, str]] = {
    "mavlink": ("neurotrack.service.mavlink.transport", "MavlinkTransport"),
    "can": ("neurotrack.service.canbus.transport", "CanTransport"),
    "memory": ("neurotrack.service.transports.memory", "MemoryTransport"),
}

MAVLINK_SCHEMES = ("udpin", "udpout", "tcp", "tcpin", "serial")
CAN_INTERFACES_VIRTUAL = ("virtual", "udp_multicast")


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed link URL.

    Attributes:
        kind: backend name: "mavlink", "can" or "memory".
        scheme: udpin/udpout/tcp/tcpin/serial for MAVLink; "can"; "memory".
        host: network host (MAVLink udp/tcp), else "".
        port: network port (MAVLink udp/tcp), else 0.
        device: serial device path (MAVLink serial), else "".
        baud: serial baud rate, else 0.
        interface: python-can interface name (CAN), else "".
        channel: python-can channel (CAN) or memory channel name, else "".
        pymavlink: the URL as pymavlink's ``mavlink_connection`` spells it ("" if not MAVLink).
    """

    kind: str
    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    interface: str = ""
    channel: str = ""
    pymavlink: str = ""

    @property
    def is_loopback(self) -> bool:
        """True if this link cannot leave the machine (used to allow --speedup)."""
        if self.kind == "memory":
            return True
        if self.kind == "can":
            return self.interface == "virtual"
        if self.scheme == "serial":
            return False
        return _is_loopback_host(self.host)


def _is_loopback_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _parse_port(text: str, url: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise ValueError(f"port must be an integer in 1..65535, got {text!r} in {url!r}")
    return int(text)


def _parse_serial(device: str, baud_text: str, url: str) -> LinkUrl:
    if not device:
        raise ValueError(f"serial link needs a device, got {url!r}")
    if not baud_text.isdigit() or int(baud_text) <= 0:
        raise ValueError(f"serial baud rate must be a positive integer, got {baud_text!r} "
                         f"in {url!r}")
    baud = int(baud_text)
    return LinkUrl("mavlink", "serial", device=device, baud=baud, pymavlink=f"{device},{baud}")


def _parse_network(scheme: str, rest: str, url: str) -> LinkUrl:
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected {scheme}:HOST:PORT, got {url!r}")
    port = _parse_port(port_text, url)
    return LinkUrl("mavlink", scheme, host=host, port=port, pymavlink=f"{scheme}:{host}:{port}")


def _parse_can(rest: str, url: str) -> LinkUrl:
    interface, sep, channel = rest.partition(":")
    if not sep or not interface or not channel:
        raise ValueError(f"expected can:INTERFACE:CHANNEL (e.g. can:socketcan:can0), got {url!r}")
    return LinkUrl("can", "can", interface=interface, channel=channel)


def parse_link_url(url: str) -> LinkUrl:
    """Parse a link URL (spellings in the module docstring).

    Raises:
        ValueError: the URL is malformed; the message names the part and the URL.
    """
    url = url.strip()
    if url.startswith("/dev/") or url.startswith("COM"):
        device, _, baud_text = url.partition(",")
        return _parse_serial(device, baud_text or "57600", url)
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise ValueError(f"expected SCHEME:..., got {url!r}")
    if scheme in {"udpin", "udpout", "tcp", "tcpin"}:
        return _parse_network(scheme, rest, url)
    if scheme == "serial":
        device, _, baud_text = rest.rpartition(":")
        return _parse_serial(device, baud_text, url)
    if scheme == "can":
        return _parse_can(rest, url)
    if scheme == "memory":
        if not rest:
            raise ValueError(f"expected memory:NAME, got {url!r}")
        return LinkUrl("memory", "memory", channel=rest)
    known = ", ".join((*MAVLINK_SCHEMES, "can", "memory"))
    raise ValueError(f"unknown link scheme {scheme!r} in {url!r}; valid: {known}")


def load_backend(name: str) -> type[Transport]:
    """Import a backend class by name.

    Raises:
        ConfigError: unknown name (the message lists the valid ones).
        TransportUnavailable: the backend's module cannot be imported (from the cause).
    """
    if name not in BACKENDS:
        valid = ", ".join(sorted(BACKENDS))
        raise ConfigError.single("link.url", f"unknown transport {name!r}; valid: {valid}")
    module_name, class_name = BACKENDS[name]
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise TransportUnavailable(f"transport {name!r} is unavailable: {exc}") from exc
    cls: type[Transport] = getattr(module, class_name)
    return cls


def _make_mavlink(config: Config, clock: Clock, cls: type[Transport]) -> Transport:
    module = importlib.import_module(BACKENDS["mavlink"][0])
    options = module.MavlinkTransportOptions(
        url=config.link_url.pymavlink,
        autopilot_system=config.link.autopilot_system,
        autopilot_component=config.link.autopilot_component,
        stream_rate_hz=config.link.stream_rate_hz,
        auto_engage=config.link.auto_engage,
        signing_key=config.signing_key,
        clock=clock.now,
        source_system=config.link.system_id,
        source_component=config.link.component_id,
        heartbeat_timeout_s=config.safety.vehicle_timeout_s,
    )
    factory: Callable[..., Transport] = cls
    return factory(options)


def _make_by_hook(config: Config, clock: Clock, cls: type[Transport]) -> Transport:
    # Backends other than MAVLink build themselves from the typed config.
    hook: Callable[[Config, Clock], Transport] | None = getattr(cls, "from_config", None)
    if hook is None:
        raise TransportUnavailable(f"{cls.__name__} has no from_config(config, clock)")
    return hook(config, clock)


_BUILDERS: dict[str, Callable[[Any, Any, Any], Transport]] = {
    "mavlink": _make_mavlink,
    "can": _make_by_hook,
    "memory": _make_by_hook,
}


def make_transport(config: Config, clock: Clock) -> Transport:
    """Build (but do not open) the transport the config's ``link.url`` names.

    Raises:
        ConfigError: unknown backend name.
        TransportUnavailable: the backend cannot be imported or built.
    """
    name = config.link_url.kind
    cls = load_backend(name)
    return _BUILDERS[name](config, clock, cls)
