"""``neurotrack status``: what the daemon and its vehicle are doing, as a ground station sees it.

Listens on ``--to`` (default ``udpout:127.0.0.1:14560``, the daemon's ground-station
endpoint) for the daemon's telemetry from ``--target`` (default 1/191): the ``NT_*``
NAMED_VALUE_FLOAT values (docs/MAVLINK.md), its STATUSTEXT and MISSION_CURRENT. It
sends a GCS HEARTBEAT first, because a ``udpin`` endpoint only replies to peers it has
heard from, then asks for the current state text (MAV_CMD_REQUEST_MESSAGE 253), which
the daemon otherwise sends only when the state changes: that text carries the reason.

Nothing stale is shown as current. A value counts only if the daemon sent it in one of
its last two batches; when the daemon has lost its vehicle it stops reporting what it
knew from it, and the vehicle line says ``stale``; when the daemon itself falls silent
for :data:`STALE_AFTER_S`, the whole table says ``STALE`` and shows no values.

Exit status: 0 after printing a status (or, with ``--watch``, on Ctrl-C or after
``--count`` updates); 1 with a message when nothing is heard within ``--timeout-s``;
2 for bad arguments.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import re
import sys
import time
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.link.ardupilot import mode_name
from neurotrack.link.signing import read_signing_key

from ..mavlink.link import MavlinkLink, MavlinkLinkError, MavMessage
from ..mavlink.statustext import StatustextAssembler
from ..mavlink.telemetry import CMD_REQUEST_MESSAGE, MSG_ID_STATUSTEXT, NAMES, STATE_NAMES
from .common import CLIENT_IDS, add_link_arguments

STALE_AFTER_S = 3.0  # silence from the daemon after which nothing it said is current
REFRESH_S = 1.0  # with --watch: redraw at least this often, so "stale" shows up
REASON_WAIT_S = 1.0  # after the first values: how long to wait for the state text
MAX_TEXT_REQUESTS = 3  # unanswered requests for the state text before giving up
BATCH_END = NAMES[-1]  # NT_ENGAGED: always sent, always last
_STATE_TEXT = re.compile(r"neurotrack: (?P<state>[a-z]+)(?: \((?P<reason>.*)\))?")


@dataclass(slots=True)
class _Value:
    value: float
    batch: int


class LinkHealth:
    """Messages heard from one sender and how many were lost (MAVLink sequence gaps)."""

    def __init__(self) -> None:
        self.received = 0
        self.lost = 0
        self.last_heard_s: float | None = None
        self._last_seq: int | None = None

    def note(self, seq: int, now: float) -> None:
        """Count one message with sequence number ``seq`` (0..255) heard at ``now`` [s]."""
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) % 256
            if gap < 128:  # a larger "gap" is a duplicate or a reordering, not a loss
                self.lost += gap
        self._last_seq = seq
        self.received += 1
        self.last_heard_s = now

    @property
    def loss_fraction(self) -> float:
        """Lost / (received + lost); 0 before anything was heard."""
        total = self.received + self.lost
        return self.lost / total if total else 0.0


class DaemonStatus:
    """Everything heard from the daemon, and what of it is still current.

    A plain class: feed it messages with :meth:`on_message`, ask :meth:`view` at a
    time ``now`` (any monotonic clock; a fake one in tests).

    Args:
        source: the daemon's (sysid, compid).
    """

    def __init__(self, source: tuple[int, int]) -> None:
        self.source = source
        self.link = LinkHealth()
        self.batches = 0
        self.last_text: str | None = None
        self.state_text: tuple[str, str | None] | None = None  # (state, reason)
        self.text_requests = 0
        self._values: dict[str, _Value] = {}
        self._last_state_code: float | None = None
        self._current: tuple[int, int | None, float] | None = None  # seq, total, stamp
        self._texts = StatustextAssembler()

    def on_message(self, msg: MavMessage, now: float) -> bool:
        """Take one message; returns True when it ended a batch of values."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.source:
            return False
        self.link.note(msg.get_seq(), now)
        kind = msg.get_type()
        if kind == "NAMED_VALUE_FLOAT":
            name = msg.name if isinstance(msg.name, str) else msg.name.decode("ascii", "replace")
            self._values[name] = _Value(float(msg.value), self.batches)
            if name == "NT_STATE" and msg.value != self._last_state_code:
                self._last_state_code = float(msg.value)
                self.text_requests = 0  # a new state: its text may be asked for again
            if name == BATCH_END:
                self.batches += 1
                return True
        elif kind == "STATUSTEXT":
            self._on_text(msg, now)
        elif kind == "MISSION_CURRENT":
            total = getattr(msg, "total", 0)
            self._current = (int(msg.seq), int(total) if total and total != 0xFFFF else None, now)
        return False

    def _on_text(self, msg: MavMessage, now: float) -> None:
        text = self._texts.add(self.source, msg.severity, msg.text, msg.id, msg.chunk_seq, now)
        if text is None:
            return
        self.last_text = text.text
        match = _STATE_TEXT.fullmatch(text.text)
        if match is not None and match["state"] in STATE_NAMES.values():
            self.state_text = (match["state"], match["reason"])
            self.text_requests = 0

    def silent_s(self, now: float) -> float | None:
        """Time since anything was heard from the daemon [s], None if never."""
        heard = self.link.last_heard_s
        return None if heard is None else max(now - heard, 0.0)

    def stale(self, now: float) -> bool:
        """True once the daemon has been silent for :data:`STALE_AFTER_S`."""
        silent = self.silent_s(now)
        return silent is not None and silent > STALE_AFTER_S

    def value(self, name: str) -> float | None:
        """A value from one of the last two batches, None if unknown, not sent or older."""
        got = self._values.get(name)
        if got is None or got.batch < self.batches - 2 or not math.isfinite(got.value):
            return None
        return got.value

    def state(self) -> str | None:
        """The daemon's state name, None if unknown."""
        code = self.value("NT_STATE")
        return None if code is None else STATE_NAMES.get(round(code), f"unknown({code:g})")

    def reason(self) -> str | None:
        """Why the daemon is in its state, from its state text (None if not heard or old)."""
        state = self.state()
        if self.state_text is None or state is None or self.state_text[0] != state:
            return None
        return self.state_text[1]

    def wants_state_text(self) -> bool:
        """True if the state's text is missing or belongs to another state (ask again)."""
        state = self.state()
        known = self.state_text is not None and self.state_text[0] == state
        return not known and self.text_requests < MAX_TEXT_REQUESTS

    def current_item(self, now: float) -> tuple[int | None, int | None]:
        """(seq, items in the mission): MISSION_CURRENT if recent, else NT_WP."""
        if self._current is not None and now - self._current[2] <= STALE_AFTER_S:
            vehicle_lost = self.value("NT_ARMED") is None
            return (None, None) if vehicle_lost else self._current[:2]
        seq = self.value("NT_WP")
        return (None if seq is None else round(seq)), None

    def view(self, now: float) -> dict[str, Any]:
        """The status as plain values (``--json`` prints exactly this)."""
        link = {"heard_s_ago": self.silent_s(now), "messages": self.link.received,
                "lost": self.link.lost, "loss_percent": round(100 * self.link.loss_fraction, 1)}
        if self.stale(now):
            return {"stale": True, **dict.fromkeys(_VALUE_KEYS), "link": link,
                    "last_text": self.last_text}
        mode = self.value("NT_MODE")
        armed = self.value("NT_ARMED")
        engaged = self.value("NT_ENGAGED")
        item, total = self.current_item(now)
        counts = {key: _int(self.value(name)) for key, name in _COUNTS.items()}
        return {
            "stale": False, "state": self.state(), "reason": self.reason(),
            "engaged": None if engaged is None else engaged >= 0.5,
            "mode": None if mode is None else mode_name(round(mode)),
            "mode_number": _int(mode), "armed": None if armed is None else armed >= 0.5,
            "vehicle_age_s": self.value("NT_VAGE"), "vehicle_stale": armed is None,
            "x_m": self.value("NT_X"), "y_m": self.value("NT_Y"),
            "speed_mps": self.value("NT_SPEED"), "command_speed_mps": self.value("NT_VCMD"),
            "current_item": item, "mission_items": total, "progress": self.value("NT_PROG"),
            "cross_track_m": self.value("NT_XTRACK"), "pos_error_m": self.value("NT_POSERR"),
            "rate_hz": self.value("NT_RATE"), "pose_age_s": self.value("NT_PAGE"), **counts,
            "link": link, "last_text": self.last_text,
        }


_COUNTS = {"missed_ticks": "NT_MISSED", "rejected_poses": "NT_REJECT"}
_VALUE_KEYS = (
    "state", "reason", "engaged", "mode", "mode_number", "armed", "vehicle_age_s",
    "vehicle_stale", "x_m", "y_m", "speed_mps", "command_speed_mps", "current_item",
    "mission_items", "progress", "cross_track_m", "pos_error_m", "rate_hz", "pose_age_s",
    "missed_ticks", "rejected_poses",
)


def _int(value: float | None) -> int | None:
    return None if value is None else round(value)


# ---------------------------------------------------------------------- rendering


def _num(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _vehicle_line(v: dict[str, Any]) -> str:
    age = v["vehicle_age_s"]
    if v["vehicle_stale"]:
        return "stale: never heard" if age is None else f"stale: not heard for {age:.1f} s"
    armed = "armed" if v["armed"] else "disarmed"
    engaged = ", engaged" if v["engaged"] else ""
    return f"{v['mode'] or 'mode -'}, {armed}{engaged} (heard {_num(age, '.1f')} s ago)"


def _item_line(v: dict[str, Any]) -> str:
    item = "-" if v["current_item"] is None else str(v["current_item"])
    if v["mission_items"] is not None:
        item += f" of {v['mission_items']} items"
    progress = v["progress"]
    return item + ("" if progress is None else f" (progress {progress:.0%})")


def _state_line(v: dict[str, Any]) -> str:
    state = v["state"] or "-"
    return state + (f" ({v['reason']})" if v["reason"] else "")


def _link_line(link: dict[str, Any]) -> str:
    heard = _num(link["heard_s_ago"], ".1f")
    return (f"heard {heard} s ago, {link['messages']} messages, {link['lost']} lost "
            f"({link['loss_percent']:.1f} %)")


def render(view: dict[str, Any], source: tuple[int, int], url: str) -> str:
    """The human-readable status table."""
    head = f"neurotrack {source[0]}/{source[1]} via {url}"
    link = view["link"]
    if view["stale"]:
        silent = link["heard_s_ago"]
        return "\n".join([
            f"{head}: STALE, nothing heard for {_num(silent, '.1f')} s",
            f"  {'link':<13} {_link_line(link)}",
            f"  {'last message':<13} {view['last_text'] or '-'}",
        ])
    rows = [
        ("state", _state_line(view)),
        ("vehicle", _vehicle_line(view)),
        ("position", f"x {_num(view['x_m'], '.2f')} m east, y {_num(view['y_m'], '.2f')} m north"),
        ("speed", f"{_num(view['speed_mps'], '.2f')} m/s "
                  f"(command {_num(view['command_speed_mps'], '.2f')} m/s)"),
        ("current item", _item_line(view)),
        ("errors", f"cross-track {_num(view['cross_track_m'], '.3f')} m, "
                   f"from reference {_num(view['pos_error_m'], '.3f')} m"),
        ("control loop", f"{_num(view['rate_hz'], '.1f')} Hz, "
                         f"{_num(view['missed_ticks'], 'd')} missed ticks"),
        ("pose", f"{_num(view['pose_age_s'], '.3f')} s old, "
                 f"{_num(view['rejected_poses'], 'd')} rejected"),
        ("link", _link_line(link)),
        ("last message", view["last_text"] or "-"),
    ]
    return "\n".join([head, *(f"  {label:<13} {text}" for label, text in rows)])


# ---------------------------------------------------------------------- the command


def _parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Show what the daemon and its vehicle are doing: state and reason, mode, "
                    "armed, position, speed, current mission item, tracking errors, the "
                    "control loop and the health of the links.",
    )
    parser.add_argument("--watch", action="store_true",
                        help="keep refreshing until Ctrl-C (or --count updates)")
    parser.add_argument("--count", type=int, default=None, metavar="N",
                        help="with --watch: stop after N updates")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object per update instead of the table")
    add_link_arguments(parser, timeout_s=5.0,
                       timeout_help="give up when nothing is heard from the daemon this long [s]")
    return parser


def _parse_args(command: str, argv: list[str]) -> argparse.Namespace:
    parser = _parser(command)
    args = parser.parse_args(argv)
    if args.count is not None and args.count < 1:
        parser.error(f"--count must be >= 1, got {args.count}")
    return args


class _Session:
    """The listening side: a link, the status model and an event per batch."""

    def __init__(self, link: MavlinkLink, target: tuple[int, int]) -> None:
        self.link = link
        self.target = target
        self.status = DaemonStatus(target)
        self.batch = asyncio.Event()
        self.text = asyncio.Event()
        link.add_handler(self._handle)

    def _handle(self, msg: MavMessage, _link: MavlinkLink) -> None:
        before = self.status.state_text
        if self.status.on_message(msg, time.monotonic()):
            self.batch.set()
        if self.status.state_text is not before:
            self.text.set()

    def request_state_text(self) -> None:
        self.status.text_requests += 1
        self.link.send(mavlink2.MAVLink_command_long_message(
            *self.target, CMD_REQUEST_MESSAGE, 0, MSG_ID_STATUSTEXT, 0, 0, 0, 0, 0, 0))

    async def wait(self, event: asyncio.Event, timeout_s: float) -> bool:
        event.clear()
        try:
            async with asyncio.timeout(timeout_s):
                await event.wait()
        except TimeoutError:
            return False
        return True


def _show(session: _Session, args: argparse.Namespace) -> None:
    view = session.status.view(time.monotonic())
    if args.json:
        print(json.dumps(view), flush=True)
        return
    if args.watch and sys.stdout.isatty():
        print("\x1b[H\x1b[2J", end="")
    print(render(view, session.target, args.to), flush=True)


def _silence_message(args: argparse.Namespace) -> str:
    sysid, compid = args.target
    return (f"neurotrack status: no answer from {sysid}/{compid} at {args.to} within "
            f"{args.timeout_s:g} s: is the daemon running and is its ground-station "
            "endpoint this one?")


async def _run(args: argparse.Namespace, key: bytes | None) -> int:
    link = MavlinkLink(args.to, name="status", source_system=CLIENT_IDS[0],
                       source_component=CLIENT_IDS[1], signing_key=key,
                       mav_type=mavlink2.MAV_TYPE_GCS)
    session = _Session(link, args.target)
    async with link:
        session.request_state_text()  # after open(): the heartbeat has gone out first
        if not await session.wait(session.batch, args.timeout_s):
            print(_silence_message(args), file=sys.stderr)
            return 1
        if session.status.wants_state_text():
            session.request_state_text()
            await session.wait(session.text, REASON_WAIT_S)
        shown = 0
        while True:
            _show(session, args)
            shown += 1
            if not args.watch or (args.count is not None and shown >= args.count):
                return 0
            await session.wait(session.batch, REFRESH_S)
            if session.status.wants_state_text():
                session.request_state_text()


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
