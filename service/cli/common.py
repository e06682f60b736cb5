"""The flags every client command shares: where the daemon is, who it is, how long to wait.

``upload``, ``mission`` and ``status`` talk to the daemon as a ground station does,
so they spell that the same way (docs/CLI.md, "Reaching the daemon")::

    --to URL           the daemon's ground-station endpoint (default udpout:127.0.0.1:14560)
    --target SYS/COMP  the daemon's MAVLink ids (default 1/191)
    --timeout-s S      how long to wait for an answer [s]
    --signing-key FILE MAVLink 2 signing key (64 hex digits or 32 raw bytes)
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from neurotrack.link.urls import LinkUrlError, parse_link_url

DEFAULT_TO = "udpout:127.0.0.1:14560"
DEFAULT_TARGET = "1/191"
CLIENT_IDS = (255, 190)  # a ground station: MAV_COMP_ID_MISSIONPLANNER, as MAVProxy is


def parse_target(text: str) -> tuple[int, int]:
    """``SYS/COMP`` as two MAVLink ids.

    Raises:
        argparse.ArgumentTypeError: not two numbers, or out of range (sysid 1..255,
            compid 0..255).
    """
    parts = text.split("/")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise argparse.ArgumentTypeError(f"want SYS/COMP, e.g. 1/191, got {text!r}")
    sysid, compid = (int(p) for p in parts)
    if not (1 <= sysid <= 255 and 0 <= compid <= 255):
        raise argparse.ArgumentTypeError(
            f"{text!r}: the system id is 1..255 and the component id 0..255")
    return sysid, compid


def mavlink_url(text: str) -> str:
    """A MAVLink link URL, checked with the one grammar (docs/LINKS.md); returned as given.

    Raises:
        argparse.ArgumentTypeError: naming the mistake and the right spelling.
    """
    try:
        parse_link_url(text, kinds=("mavlink",))
    except LinkUrlError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc.problem}") from None
    return text


def positive_seconds(text: str) -> float:
    """A finite number of seconds > 0 (an argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"want a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"want a number of seconds > 0, got {text!r}")
    return value


def add_link_arguments(parser: argparse.ArgumentParser, *, timeout_s: float,
                       timeout_help: str) -> None:
    """Add ``--to``, ``--target``, ``--timeout-s`` and ``--signing-key`` to ``parser``.

    Args:
        parser: the command's parser.
        timeout_s: the command's default for ``--timeout-s`` [s].
        timeout_help: what the timeout bounds, in the command's terms.
    """
    group = parser.add_argument_group("reaching the daemon")
    group.add_argument("--to", default=DEFAULT_TO, type=mavlink_url, metavar="URL",
                       help=f"the daemon's ground-station endpoint, a link URL as pymavlink "
                            f"and MAVProxy spell it (docs/LINKS.md; default {DEFAULT_TO})")
    group.add_argument("--target", default=parse_target(DEFAULT_TARGET), type=parse_target,
                       metavar="SYS/COMP",
                       help=f"the daemon's MAVLink system/component ids (default {DEFAULT_TARGET})")
    group.add_argument("--timeout-s", type=positive_seconds, default=timeout_s, metavar="S",
                       help=f"{timeout_help} (default {timeout_s:g})")
    group.add_argument("--signing-key", type=Path, metavar="FILE",
                       help="MAVLink 2 signing key file: 64 hex digits or 32 raw bytes "
                            "(the daemon's link.signing_key_path)")
