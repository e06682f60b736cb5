"""``neurotrack upload`` and ``neurotrack mission download|clear|set-current``.

    neurotrack upload FILE [--to URL] [--format wpl|yaml|csv] [--signing-key FILE]
    neurotrack mission download [--to URL] [-o FILE] [--format ...] [--signing-key FILE]
    neurotrack mission clear [--to URL] [--signing-key FILE]
    neurotrack mission set-current SEQ [--to URL] [--signing-key FILE]
    (all also take --target SYS/COMP, --timeout-s S, --retries N)

``upload`` validates the whole file before sending anything, uploads it with
the MAVLink mission protocol, downloads it back and compares item by item at
wire precision. Exit status: 0 done, 1 protocol failure / timeout / mismatch,
2 bad file or usage. ``--to`` defaults to the daemon's ground-station endpoint
(udpout:127.0.0.1:14560); the client is sysid 255 / compid 190 and talks to the
daemon's mission server at 1/191.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from neurotrack.link.signing import SigningKeyError, read_signing_key
from neurotrack.link.urls import parse_link_url

from ..mission.client import (
    ClearTransfer,
    DownloadTransfer,
    MissionTransfer,
    TransferOutcome,
    UploadTransfer,
    run_transfer,
)
from ..mission.files import (
    FORMATS,
    READ_FORMATS,
    WaypointFileError,
    read_mission_file,
    write_waypoint_file,
)
from ..mission.model import MissionItem
from ..mission.protocol import TransferTimeouts, wire_key
from .common import CLIENT_IDS, add_link_arguments

EXIT_OK, EXIT_PROTOCOL, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad arguments or a bad input file (exit status 2)."""


def main(command: str, argv: list[str]) -> int:
    """Run ``upload`` or ``mission ...``; returns the exit status."""
    parser = _upload_parser() if command == "upload" else _mission_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    try:
        if command == "upload":
            return _upload(args)
        return {"download": _download, "clear": _clear, "set-current": _set_current}[
            args.action](args)
    except (UsageError, WaypointFileError) as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return EXIT_PROTOCOL


# ---------------------------------------------------------------------- arguments


def _common(parser: argparse.ArgumentParser) -> None:
    add_link_arguments(parser, timeout_s=1.5,
                       timeout_help="wait this long for each reply [s] (the mission guide's)")
    parser.add_argument("--retries", type=int, default=5, metavar="N",
                        help="re-send a message this many times before giving up (default 5)")


def _upload_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="neurotrack upload",
                                     description="Upload a waypoint file and verify it.")
    parser.add_argument("file", type=Path, help="a .waypoints (QGC WPL 110), .plan "
                        "(QGroundControl), .yaml or .csv file")
    parser.add_argument("--format", choices=READ_FORMATS,
                        help="file format (default: by extension)")
    _common(parser)
    return parser


def _mission_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="neurotrack mission",
                                     description="Download, clear or restart the daemon's mission.")
    sub = parser.add_subparsers(dest="action", required=True)
    down = sub.add_parser("download", help="print the mission; -o writes it to a file")
    down.add_argument("-o", "--output", type=Path, metavar="FILE",
                      help="write the mission to FILE (.waypoints, .yaml or .csv)")
    down.add_argument("--format", choices=FORMATS, help="output format (default: by extension)")
    _common(down)
    _common(sub.add_parser("clear", help="clear the mission"))
    current = sub.add_parser("set-current", help="start the mission from item SEQ")
    current.add_argument("seq", type=_item_seq, metavar="SEQ",
                         help="the item to start from, counted as ground stations count "
                              "(an ArduPilot home item is 0)")
    _common(current)
    return parser


# ---------------------------------------------------------------------- commands


def _upload(args: argparse.Namespace) -> int:
    mission = read_mission_file(args.file, args.format)  # everything checked before any I/O
    items = mission.items
    with _Connection(args) as conn:
        start = time.monotonic()
        upload = UploadTransfer(items, **conn.transfer_args())
        outcome = conn.run(upload)
        if not outcome.ok:
            print(f"upload failed: {mission.in_file_terms(outcome.reason)}", file=sys.stderr)
            return EXIT_PROTOCOL
        back = conn.run(DownloadTransfer(**conn.transfer_args()))
        elapsed = time.monotonic() - start
    if not back.ok:
        print(f"uploaded, but the verifying download failed: {back.reason}", file=sys.stderr)
        return EXIT_PROTOCOL
    mismatch = compare(items, back.items, upload.local_scale)
    if mismatch is not None:
        print(f"uploaded, but the download differs: {mismatch}", file=sys.stderr)
        return EXIT_PROTOCOL
    driven = sum(it.is_waypoint for it in items)
    home = " + home" if any(it.is_home for it in items) else ""
    print(f"uploaded {args.file}: {_count(driven, 'waypoint')}{home} "
          f"({_count(len(items), 'item')}) to {args.to} in {elapsed:.2f} s, verified by "
          f"download ({_count(outcome.resends + back.resends, 'resend')})")
    return EXIT_OK


def _count(n: int, noun: str) -> str:
    """``1 waypoint``, ``2 waypoints``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _download(args: argparse.Namespace) -> int:
    with _Connection(args) as conn:
        outcome = conn.run(DownloadTransfer(**conn.transfer_args()))
    if not outcome.ok:
        print(f"download failed: {outcome.reason}", file=sys.stderr)
        return EXIT_PROTOCOL
    print(describe(outcome.items))
    if args.output is not None:
        for warning in write_waypoint_file(args.output, outcome.items, args.format):
            print(f"warning: {warning}", file=sys.stderr)
        print(f"wrote {_count(len(outcome.items), 'item')} to {args.output}")
    return EXIT_OK


def _clear(args: argparse.Namespace) -> int:
    with _Connection(args) as conn:
        outcome = conn.run(ClearTransfer(**conn.transfer_args()))
    if not outcome.ok:
        print(f"clear failed: {outcome.reason}", file=sys.stderr)
        return EXIT_PROTOCOL
    print("mission cleared")
    return EXIT_OK


def _set_current(args: argparse.Namespace) -> int:
    with _Connection(args) as conn:
        ok, text = conn.set_current(args.seq)
    if not ok:
        print(f"set-current failed: {text}", file=sys.stderr)
        return EXIT_PROTOCOL
    print(text)
    return EXIT_OK


# ---------------------------------------------------------------------- helpers


def compare(sent: Sequence[MissionItem], got: Sequence[MissionItem],
            local_scale: float | None) -> str | None:
    """None if the download equals the upload at wire precision, else the first difference."""
    if len(sent) != len(got):
        return f"{len(got)} items came back for {len(sent)} sent"
    for a, b in zip(sent, got, strict=True):
        if wire_key(a, local_scale) != wire_key(b, local_scale):
            return f"item {a.seq}: sent {a}, got {b}"
    return None


def describe(items: Sequence[MissionItem]) -> str:
    """A table of items; local ones in ENU (x east, y north) as in our files."""
    if not items:
        return "mission is empty"
    lines = [f"{len(items)} items:"]
    for it in items:
        if it.is_global:
            where = f"lat {it.x:.7f}  lon {it.y:.7f}  alt {it.z:g} m (frame {it.frame})"
        else:
            where = f"x {it.y:.3f} m east  y {it.x:.3f} m north (MAV_FRAME_LOCAL_NED)"
        role = "home" if it.is_home else f"cmd {it.command}"
        lines.append(f"  {it.seq:4d}  {role:7s}  {where}")
    return "\n".join(lines)


def _item_seq(text: str) -> int:
    """A mission item number: 0 .. 65535 (MISSION_SET_CURRENT's uint16), ASCII digits."""
    if not (text.isascii() and text.isdigit()) or int(text) > 0xFFFF:
        raise argparse.ArgumentTypeError(
            f"must be an item number 0..65535, got {text[:80]!r}")
    return int(text)


class _Connection:
    """A pymavlink connection as the client (255/190), signed if asked."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.target: tuple[int, int] = args.target
        self.url: str = args.to
        try:
            self.timeouts = TransferTimeouts(
                default_s=args.timeout_s, item_s=min(0.25, args.timeout_s), retries=args.retries)
        except ValueError as exc:
            raise UsageError(str(exc).replace("TransferTimeouts.default_s", "--timeout-s")
                             .replace("TransferTimeouts.retries", "--retries")) from exc
        try:
            key = read_signing_key(args.signing_key) if args.signing_key is not None else None
        except SigningKeyError as exc:
            raise UsageError(str(exc)) from exc
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil

        url = parse_link_url(args.to, kinds=("mavlink",))  # checked already by the parser
        try:
            self.conn: Any = mavutil.mavlink_connection(
                url.pymavlink, source_system=CLIENT_IDS[0], source_component=CLIENT_IDS[1])
        except Exception as exc:  # pymavlink raises bare Exceptions (a port it cannot open)
            raise UsageError(f"cannot open --to {args.to!r}: {exc}") from exc
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)

    def __enter__(self) -> _Connection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.conn.close()

    def transfer_args(self) -> dict[str, Any]:
        send: Callable[[Any], None] = self.conn.mav.send
        return {"send": send, "clock": time.monotonic, "own_ids": CLIENT_IDS,
                "target": self.target, "timeouts": self.timeouts}

    def no_answer(self) -> str:
        """What to say when the daemon never answers."""
        return (f"no answer from {self.target[0]}/{self.target[1]} at {self.url}: is the "
                "daemon running and is its ground-station endpoint this one?")

    def run(self, transfer: MissionTransfer) -> TransferOutcome:
        """Run ``transfer``; says so at once on stderr if its first message goes unanswered."""
        def warn() -> None:
            print(f"{self.no_answer()} (still trying)", file=sys.stderr, flush=True)

        outcome = run_transfer(self.conn, transfer, on_unanswered=warn)
        if not outcome.ok and transfer.unanswered:
            return dataclasses.replace(outcome, reason=self.no_answer())
        return outcome

    def set_current(self, seq: int) -> tuple[bool, str]:
        """MISSION_SET_CURRENT, resent until MISSION_CURRENT comes back (bounded)."""
        heard = False
        for attempt in range(self.timeouts.retries + 1):
            if attempt == 1 and not heard:
                print(f"{self.no_answer()} (still trying)", file=sys.stderr, flush=True)
            self.conn.mav.mission_set_current_send(*self.target, seq)
            deadline = time.monotonic() + self.timeouts.default_s
            refusal: str | None = None
            while (left := deadline - time.monotonic()) > 0:
                msg = self.conn.recv_match(type=["MISSION_CURRENT", "STATUSTEXT"],
                                           blocking=True, timeout=left)
                if msg is None or (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
                    continue
                heard = True
                if msg.get_type() == "STATUSTEXT":  # the server says why before answering
                    refusal = (refusal or "") + str(msg.text)
                elif refusal is not None and "set-current refused" in refusal:
                    return False, f"{refusal}; the mission stays at item {msg.seq}"
                else:  # the home item maps to the first waypoint
                    return True, f"mission starts at item {msg.seq}"
        if heard:
            return False, (f"timeout: no MISSION_CURRENT from {self.target[0]}/"
                           f"{self.target[1]} after {self.timeouts.retries} retries")
        return False, self.no_answer()
