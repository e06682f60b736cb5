"""Choosing a transport backend by the kind of the configured link URL.

A lazy table, as in python-can's ``can/interfaces/__init__.py``: a backend's
module is imported only when it is used, so a MAVLink rover never imports
cantools and a CAN rover never imports pymavlink.

The backend name is the kind of ``link.url`` as :mod:`neurotrack.link.urls`
parses it (the one grammar; docs/LINKS.md): ``mavlink``, ``can`` or ``memory``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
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
        url=config.link_url,
        autopilot_system=config.link.autopilot_system,
        autopilot_component=config.link.autopilot_component,
        stream_rate_hz=config.link.stream_rate_hz,
        auto_engage=config.link.auto_engage,
        signing_key=config.signing_key,
        clock=clock.now,
        speedup=clock.speedup,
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
