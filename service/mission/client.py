"""The client side of the MAVLink mission protocol: upload, download, clear.

Each transfer is a plain state machine (MAVSDK's ``MavlinkMissionTransferClient``
shape): ``start()`` sends the first message, ``handle(msg)`` takes every received
message (it ignores what is not for it), ``poll(now)`` runs the timeouts, and
``outcome`` is set once the transfer has ended. Messages go out through an
injected ``send`` callable, time comes from an injected clock, so tests drive it
with a fake clock and lossy in-memory links. :func:`run_transfer` is the thin
blocking pump the CLI uses over a pymavlink connection.

Timeouts (mission guide): the client waits ``default_s`` (1.5 s) for the reply
to COUNT / REQUEST_LIST / CLEAR_ALL and for the next request after an item,
``item_s`` (0.25 s) for an item it requested; it re-sends its last message up to
``retries`` (5) times, counted per step, then gives up with a timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .model import MissionItem
from .protocol import (
    RESULT_ACCEPTED,
    AmbiguousScaleError,
    MavMessage,
    TransferTimeouts,
    choose_local_scale,
    decode_items,
    is_mission_type,
    max_abs_local_m,
    raw_item_from_message,
    result_name,
)

__all__ = [
    "ClearTransfer",
    "DownloadTransfer",
    "MissionTransfer",
    "TransferOutcome",
    "UploadTransfer",
    "run_transfer",
]

Send = Callable[[MavMessage], None]


@dataclass(frozen=True, slots=True)
class TransferOutcome:
    """How a transfer ended.

    Attributes:
        ok: True if the server accepted (upload, clear) or all items arrived (download).
        reason: one line for people ("accepted", "MAV_MISSION_DENIED: ...", "timeout ...").
        result: the server's MAV_MISSION_RESULT, if it sent one.
        items: the downloaded items (download only).
        resends: how many messages were re-sent after a timeout.
    """

    ok: bool
    reason: str
    result: int | None = None
    items: tuple[MissionItem, ...] = ()
    resends: int = 0


class MissionTransfer:
    """Shared machinery: addressing, timeouts, resends, the server's STATUSTEXT.

    Args:
        send: sends one pymavlink message (packed with the client's own ids).
        clock: monotonic time [s].
        own_ids: the client's (sysid, compid); replies addressed elsewhere are ignored.
        target: the server's (sysid, compid).
        timeouts: the mission guide's timeouts and retries.
    """

    def __init__(self, *, send: Send, clock: Callable[[], float],
                 own_ids: tuple[int, int] = (255, 190), target: tuple[int, int] = (1, 191),
                 timeouts: TransferTimeouts | None = None) -> None:
        self._send = send
        self._clock = clock
        self._own = own_ids
        self.target = target
        self.timeouts = timeouts or TransferTimeouts()
        self.outcome: TransferOutcome | None = None
        self.notes: list[str] = []  # STATUSTEXT from the server, in order
        self._last: MavMessage | None = None
        self._deadline_s = float("inf")
        self._retries_left = self.timeouts.retries
        self._resends = 0
        self._wait_s = self.timeouts.default_s
        self.heard_target = False  # anything at all came from the server

    @property
    def unanswered(self) -> bool:
        """True once a message had to be re-sent and the server has never been heard."""
        return self._resends > 0 and not self.heard_target

    @property
    def done(self) -> bool:
        """True once :attr:`outcome` is set."""
        return self.outcome is not None

    def start(self) -> None:
        """Send the first message."""
        raise NotImplementedError

    def handle(self, msg: MavMessage) -> None:
        """Take one received message; ignored unless from the server and for us."""
        if self.done or (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return
        self.heard_target = True
        if msg.get_type() == "STATUSTEXT":
            self._note(msg)
            return
        targets = (getattr(msg, "target_system", None), getattr(msg, "target_component", None))
        if targets != self._own:
            return
        self._on_message(msg)

    def poll(self, now: float) -> None:
        """Re-send the last message on a timeout, or give up after the retries."""
        if self.done or now < self._deadline_s or self._last is None:
            return
        if self._retries_left <= 0:
            self._fail(f"timeout: no reply from {self.target[0]}/{self.target[1]} after "
                       f"{self.timeouts.retries} retries ({self._last.get_type()})")
            return
        self._retries_left -= 1
        self._resends += 1
        self._emit(self._last, self._wait_s)

    def abort(self, reason: str) -> None:
        """End the transfer as failed (e.g. the caller's own deadline passed)."""
        if not self.done:
            self._fail(reason)

    # ------------------------------------------------------------------ for subclasses

    def _on_message(self, msg: MavMessage) -> None:
        raise NotImplementedError

    def _emit(self, msg: MavMessage, wait_s: float, *, progress: bool = False) -> None:
        """Send ``msg``, remember it for resends, wait ``wait_s`` for the reply."""
        if progress:
            self._retries_left = self.timeouts.retries
        self._last, self._wait_s = msg, wait_s
        self._deadline_s = self._clock() + wait_s
        self._send(msg)

    def _ack_result(self, msg: MavMessage) -> None:
        """End the transfer with the server's MISSION_ACK."""
        if msg.type == RESULT_ACCEPTED:
            self._succeed()
            return
        name = result_name(msg.type)
        # Our server says why in a STATUSTEXT "mission denied: <why>" before the ACK:
        # keep the why, not a second spelling of the result's name.
        prefix = f"mission {name.removeprefix('MAV_MISSION_').lower()}: "
        notes = [note.removeprefix(prefix) for note in self.notes]
        why = f": {' '.join(notes)}" if notes else ""
        self._fail(f"{name}{why}", result=int(msg.type))

    def _succeed(self, items: tuple[MissionItem, ...] = ()) -> None:
        self.outcome = TransferOutcome(True, "accepted", RESULT_ACCEPTED, items, self._resends)

    def _fail(self, reason: str, result: int | None = None) -> None:
        self.outcome = TransferOutcome(False, reason, result, (), self._resends)

    def _note(self, msg: MavMessage) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
        if getattr(msg, "chunk_seq", 0) and self.notes:
            self.notes[-1] += text
        else:
            self.notes.append(text)


class UploadTransfer(MissionTransfer):
    """Send ``items`` (seq 0..n-1) and wait for the server's MISSION_ACK."""

    def __init__(self, items: Sequence[MissionItem], *, send: Send, clock: Callable[[], float],
                 own_ids: tuple[int, int] = (255, 190), target: tuple[int, int] = (1, 191),
                 timeouts: TransferTimeouts | None = None) -> None:
        super().__init__(send=send, clock=clock, own_ids=own_ids, target=target,
                         timeouts=timeouts)
        self.items = tuple(items)
        if [it.seq for it in self.items] != list(range(len(self.items))):
            raise ValueError("items must carry seq 0..n-1 in order")
        self.local_scale = choose_local_scale(max_abs_local_m(self.items))
        self._highest_sent = -1

    def start(self) -> None:
        t = self.target
        self._emit(mavlink2.MAVLink_mission_count_message(t[0], t[1], len(self.items), 0),
                   self.timeouts.default_s)

    def _on_message(self, msg: MavMessage) -> None:
        kind = msg.get_type()
        if kind == "MISSION_ACK" and is_mission_type(msg.mission_type):
            if msg.type == RESULT_ACCEPTED and self._highest_sent < len(self.items) - 1:
                self._fail("the server accepted before it had every item")
                return
            self._ack_result(msg)
        elif kind in {"MISSION_REQUEST_INT", "MISSION_REQUEST"} and is_mission_type(
            msg.mission_type
        ):
            if not 0 <= msg.seq < len(self.items):
                self._fail(f"the server asked for item {msg.seq} of {len(self.items)}")
                return
            item = self.items[msg.seq]
            t = self.target
            out = (item.to_float_message(*t) if kind == "MISSION_REQUEST"
                   else item.to_message(*t, local_scale=self.local_scale))
            progress = msg.seq > self._highest_sent
            self._highest_sent = max(self._highest_sent, msg.seq)
            self._emit(out, self.timeouts.default_s, progress=progress)


class DownloadTransfer(MissionTransfer):
    """Fetch the server's mission item by item, then acknowledge it."""

    def __init__(self, *, send: Send, clock: Callable[[], float],
                 own_ids: tuple[int, int] = (255, 190), target: tuple[int, int] = (1, 191),
                 timeouts: TransferTimeouts | None = None) -> None:
        super().__init__(send=send, clock=clock, own_ids=own_ids, target=target,
                         timeouts=timeouts)
        self._count: int | None = None
        self._raw: list[MissionItem] = []
        self._int_form: list[bool] = []

    def start(self) -> None:
        t = self.target
        self._emit(mavlink2.MAVLink_mission_request_list_message(t[0], t[1], 0),
                   self.timeouts.default_s)

    def _on_message(self, msg: MavMessage) -> None:
        kind = msg.get_type()
        if not is_mission_type(getattr(msg, "mission_type", 0)):
            return
        if kind == "MISSION_COUNT" and self._count is None:
            self._count = int(msg.count)
            self._next(progress=True)
        elif kind in {"MISSION_ITEM_INT", "MISSION_ITEM"} and self._count is not None:
            if msg.seq != len(self._raw):
                return  # a duplicate or stray: our request for the expected one stands
            self._raw.append(raw_item_from_message(msg))
            self._int_form.append(kind == "MISSION_ITEM_INT")
            self._next(progress=True)
        elif kind == "MISSION_ACK" and msg.type != RESULT_ACCEPTED:
            self._ack_result(msg)

    def _next(self, *, progress: bool) -> None:
        t = self.target
        assert self._count is not None
        if len(self._raw) < self._count:
            self._emit(mavlink2.MAVLink_mission_request_int_message(
                t[0], t[1], len(self._raw), 0), self.timeouts.item_s, progress=progress)
            return
        try:
            items, _ = decode_items(self._raw, self._int_form)
        except AmbiguousScaleError as exc:
            self._fail(str(exc))
            return
        self._send(mavlink2.MAVLink_mission_ack_message(t[0], t[1], RESULT_ACCEPTED, 0))
        self._succeed(items)


class ClearTransfer(MissionTransfer):
    """Clear the server's mission (MISSION_CLEAR_ALL) and wait for its MISSION_ACK."""

    def start(self) -> None:
        t = self.target
        self._emit(mavlink2.MAVLink_mission_clear_all_message(t[0], t[1], 0),
                   self.timeouts.default_s)

    def _on_message(self, msg: MavMessage) -> None:
        if msg.get_type() == "MISSION_ACK" and is_mission_type(msg.mission_type):
            self._ack_result(msg)


def run_transfer(conn: object, transfer: MissionTransfer, *, poll_s: float = 0.02,
                 clock: Callable[[], float] = time.monotonic,
                 on_unanswered: Callable[[], None] | None = None) -> TransferOutcome:
    """Run a transfer to its end over a pymavlink connection (blocking).

    ``transfer`` must have been built with ``send=conn.mav.send`` and the same
    clock. The loop is bounded: every step of the transfer is bounded by its
    retries, and a hard deadline backs that up. ``on_unanswered`` is called once,
    at the first timeout, if nothing has been heard from the server by then.
    """
    t = transfer.timeouts
    hard_deadline = clock() + (t.retries + 1) * t.default_s * (2 + _size_hint(transfer))
    transfer.start()
    warned = False
    while transfer.outcome is None:
        msg = conn.recv_match(blocking=True, timeout=poll_s)  # type: ignore[attr-defined]
        if msg is not None:
            transfer.handle(msg)
        now = clock()
        transfer.poll(now)
        if on_unanswered is not None and not warned and transfer.unanswered:
            warned = True
            on_unanswered()
        if transfer.outcome is None and now > hard_deadline:
            transfer.abort("timeout: the transfer did not finish in time")
    assert transfer.outcome is not None
    return transfer.outcome


def _size_hint(transfer: MissionTransfer) -> int:
    if isinstance(transfer, UploadTransfer):
        return len(transfer.items)
    return 2000 if isinstance(transfer, DownloadTransfer) else 1
