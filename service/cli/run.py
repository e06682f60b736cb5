"""``neurotrack run``: the companion daemon's command line.

    neurotrack run [--config PATH] [--link URL] [--gcs URL|none] [--rate HZ]
                   [--state-dir PATH] [--auto-engage] [--speedup N] [--log-level LEVEL]

Without ``--config`` the built-in defaults apply; they match the simulator's
defaults, so ``neurotrack sim`` and ``neurotrack run`` in two terminals just
work. Flags override the file for what a bench user or test harness changes.
``--speedup`` runs the daemon clock N times faster, for SITL only: it is refused
unless every link is loopback or virtual.

Exit status: 0 after SIGTERM/SIGINT (zero setpoints streamed first), 2 for a bad
configuration (reported before any link is touched), 1 when start-up fails
(a link that cannot be opened, a missing backend, an unusable mission store).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from pathlib import Path

from neurotrack.link.clock import PRECISE_WAIT_S, ScaledClock

from ..config import Config, load_config
from ..errors import ConfigError, InitializationError
from ..logs import setup_logging
from ..transports.base import TransportError

EXIT_OK = 0
EXIT_STARTUP_FAILED = 1
EXIT_BAD_CONFIG = 2

_log = logging.getLogger("neurotrack.daemon")


def _parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Run the companion daemon: read the rover's pose, track the mission "
        "with the configured controller at a fixed rate, stream velocity setpoints.")
    parser.add_argument("--config", type=Path, help="YAML config (default: built-in defaults)")
    parser.add_argument("--link", metavar="URL", help="autopilot link: a pymavlink URL "
                        "(udpin:127.0.0.1:14550, /dev/ttyACM0,57600) or can:INTERFACE:CHANNEL")
    parser.add_argument("--gcs", metavar="URL", help="ground-station MAVLink endpoint "
                        "(default udpin:127.0.0.1:14560; 'none' disables it)")
    parser.add_argument("--rate", type=float, metavar="HZ", help="control rate, 10..200 Hz")
    parser.add_argument("--state-dir", type=Path, metavar="PATH",
                        help="mission store and run logs")
    parser.add_argument("--auto-engage", action="store_true", default=None,
                        help="set GUIDED and arm when a mission is loaded (default: off)")
    parser.add_argument("--speedup", type=float, metavar="N",
                        help="accelerated clock for SITL (loopback/virtual links only)")
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"),
                        help="how much goes to stderr (the journal under systemd); default: "
                        "the config's storage.log_level, info")
    return parser


def overrides_from_args(args: argparse.Namespace) -> dict[str, object]:
    """The dotted-key overrides the flags stand for."""
    out: dict[str, object] = {}
    if args.link is not None:
        out["link.url"] = args.link
    if args.gcs is not None:
        out["link.gcs_url"] = None if args.gcs.lower() == "none" else args.gcs
    if args.rate is not None:
        out["loop.rate_hz"] = args.rate
    if args.state_dir is not None:
        out["storage.state_dir"] = str(args.state_dir)
    if args.auto_engage:
        out["link.auto_engage"] = True
    if args.speedup is not None:
        out["loop.speedup"] = args.speedup
    if args.log_level is not None:
        out["storage.log_level"] = args.log_level
    return out


async def _serve(config: Config) -> int:
    from ..daemon import Daemon

    clock = ScaledClock(config.loop.speedup, precise_wait_s=PRECISE_WAIT_S)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        daemon = Daemon(config, clock)
        return await daemon.run(stop)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack run``; returns the exit status."""
    args = _parser(command).parse_args(argv)
    try:
        config = load_config(args.config, overrides_from_args(args))
    except ConfigError as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    setup_logging(config.storage.log_level)
    try:
        return asyncio.run(_serve(config))
    except ConfigError as exc:  # raised by a backend checking its section (e.g. the DBC)
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    except (InitializationError, TransportError, OSError) as exc:
        _log.error("event=startup_failed error=%r", str(exc))
        print(f"neurotrack {command}: cannot start: {exc}", file=sys.stderr)
        return EXIT_STARTUP_FAILED
