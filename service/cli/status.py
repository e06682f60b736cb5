"""``neurotrack status``: what the daemon is doing, read from what it publishes.

Listens, like a ground station, for the daemon's NAMED_VALUE_FLOAT telemetry and
STATUSTEXT (from sysid 1 / compid 191 unless told otherwise) on ``--to`` (default
``udpout:127.0.0.1:14560``, the daemon's GCS endpoint). It sends a GCS HEARTBEAT
first, because a ``udpin`` endpoint only replies to peers it has heard from.

Exit status: 0 after printing a status (or, with ``--watch``, on Ctrl-C or after
``--count`` updates); 1 with a message when nothing is heard within ``--timeout``
(with ``--watch``: when the daemon falls silent that long); 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.link.signing import read_signing_key

from ..mavlink.link import MavlinkLink, MavlinkLinkError, MavMessage
from ..mavlink.statustext import StatustextAssembler
from ..mavlink.telemetry import NAMES, STATE_NAMES

DEFAULT_URL = "udpout:127.0.0.1:14560"
REFRESH_S = 0.5

# NAMED_VALUE_FLOAT name -> (JSON key, label, unit format)
FIELDS: dict[str, tuple[str, str, str]] = {
    "NT_STATE": ("state", "state", "{}"),
    "NT_ENGAGED": ("engaged", "engaged", "{}"),
    "NT_XTRACK": ("cross_track_m", "cross-track error", "{:.3f} m"),
    "NT_POSERR": ("pos_error_m", "position error", "{:.3f} m"),
    "NT_RATE": ("rate_hz", "loop rate", "{:.1f} Hz"),
    "NT_MISSED": ("missed_ticks", "missed ticks", "{:.0f}"),
    "NT_REJECT": ("rejected_poses", "rejected poses", "{:.0f}"),
    "NT_WP": ("waypoint_index", "waypoint", "{:.0f}"),
    "NT_PAGE": ("pose_age_s", "pose age", "{:.3f} s"),
    "NT_PROG": ("progress", "mission progress", "{:.0%}"),
}
_COUNTS = {"NT_MISSED", "NT_REJECT", "NT_WP"}


@dataclass
class Heard:
    """The latest of everything heard from the daemon."""

    values: dict[str, float] = field(default_factory=dict)
    last_value_s: float | None = None
    last_text: str | None = None
    updates: int = 0

    def complete(self) -> bool:
        return all(name in self.values for name in NAMES)

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, (key, _, _) in FIELDS.items():
            out[key] = _decode(name, self.values.get(name))
        out["last_text"] = self.last_text
        return out


def _decode(name: str, value: float | None) -> Any:
    if value is None or math.isnan(value):
        return None
    if name == "NT_STATE":
        return STATE_NAMES.get(int(value), f"unknown({value:g})")
    if name == "NT_ENGAGED":
        return value >= 0.5
    if name in _COUNTS:
        return int(value)
    return value


def render(heard: Heard, source: tuple[int, int], url: str) -> str:
    """The human-readable status table."""
    lines = [f"neurotrack daemon {source[0]}/{source[1]} via {url}"]
    for name, (_, label, fmt) in FIELDS.items():
        value = _decode(name, heard.values.get(name))
        if value is None:
            shown = "-" if name in heard.values else "?"
        elif isinstance(value, bool):
            shown = "yes" if value else "no"
        else:
            shown = fmt.format(value)
        lines.append(f"  {label:<18} {shown}")
    lines.append(f"  {'last message':<18} {heard.last_text or '-'}")
    return "\n".join(lines)


def _parse_args(command: str, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Show the daemon's state, tracking error, loop rate and counters.",
    )
    parser.add_argument("--to", default=DEFAULT_URL, help=f"MAVLink URL (default {DEFAULT_URL})")
    parser.add_argument("--watch", action="store_true", help="refresh live until Ctrl-C")
    parser.add_argument("--count", type=int, default=None, help="with --watch: stop after N")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait (default 5)")
    parser.add_argument("--json", action="store_true", help="print JSON (one object per update)")
    parser.add_argument("--system", type=int, default=1, help="daemon sysid (default 1)")
    parser.add_argument("--component", type=int, default=191, help="daemon compid (default 191)")
    parser.add_argument("--signing-key", type=Path, default=None,
                        help="MAVLink 2 signing key file (64 hex digits or 32 raw bytes)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        parser.error(f"--timeout must be a number > 0, got {args.timeout}")
    if args.count is not None and args.count < 1:
        parser.error(f"--count must be >= 1, got {args.count}")
    return args


class _Listener:
    def __init__(self, source: tuple[int, int]) -> None:
        self.source = source
        self.heard = Heard()
        self.changed = asyncio.Event()
        self._texts = StatustextAssembler()

    def handle(self, msg: MavMessage, _link: MavlinkLink) -> None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.source:
            return
        kind = msg.get_type()
        if kind == "NAMED_VALUE_FLOAT" and msg.name in FIELDS:
            self.heard.values[msg.name] = float(msg.value)
            self.heard.last_value_s = time.monotonic()
            if msg.name == NAMES[-1]:
                self.heard.updates += 1
                self.changed.set()
        elif kind == "STATUSTEXT":
            text = self._texts.add(self.source, msg.severity, msg.text, msg.id,
                                   msg.chunk_seq, time.monotonic())
            if text is not None:
                self.heard.last_text = text.text


def _show(heard: Heard, args: argparse.Namespace, source: tuple[int, int]) -> None:
    if args.json:
        print(json.dumps(heard.as_json()), flush=True)
    else:
        if args.watch and sys.stdout.isatty():
            print("\x1b[H\x1b[2J", end="")
        print(render(heard, source, args.to), flush=True)


async def _wait_update(listener: _Listener, timeout_s: float) -> bool:
    listener.changed.clear()
    try:
        async with asyncio.timeout(timeout_s):
            await listener.changed.wait()
    except TimeoutError:
        return False
    return True


def _silence_message(args: argparse.Namespace, source: tuple[int, int], heard_before: bool) -> str:
    who = f"daemon {source[0]}/{source[1]} on {args.to}"
    if heard_before:
        return f"neurotrack status: the {who} fell silent for {args.timeout:g} s"
    return (f"neurotrack status: nothing heard from the {who} within {args.timeout:g} s; "
            "is it running, and is --to its GCS endpoint?")


async def _run(args: argparse.Namespace, key: bytes | None) -> int:
    source = (args.system, args.component)
    listener = _Listener(source)
    link = MavlinkLink(args.to, name="status", source_system=255, source_component=190,
                       signing_key=key, mav_type=mavlink2.MAV_TYPE_GCS)
    link.add_handler(listener.handle)
    async with link:
        shown = 0
        while True:
            if not await _wait_update(listener, args.timeout):
                print(_silence_message(args, source, heard_before=shown > 0), file=sys.stderr)
                return 1
            _show(listener.heard, args, source)
            shown += 1
            if not args.watch or (args.count is not None and shown >= args.count):
                return 0
            await asyncio.sleep(REFRESH_S)


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack status``; returns the exit status."""
    args = _parse_args(command, argv)
    try:
        key = read_signing_key(args.signing_key) if args.signing_key else None
        return asyncio.run(_run(args, key))
    except (ValueError, OSError, MavlinkLinkError) as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1
    except KeyboardInterrupt:
        return 0
