"""The daemon's MAVLink mission server (upload, download, clear, set-current).

A plain state machine: the daemon feeds it every received message with
``handle(msg, link)`` and calls ``poll(now)`` at >= 10 Hz for timeouts; replies
go back through the link the request came in on, addressed to the sender's
sysid/compid. Messages not addressed to (system_id, component_id) are ignored,
as is everything that is not mission protocol.

Upload (client -> server)::

    MISSION_COUNT(n) -> REQUEST_INT(0) -> ITEM(_INT)(0) -> ... -> REQUEST_INT(n-1)
    -> ITEM(_INT)(n-1) -> [validate, convert, persist, switch] -> MISSION_ACK(ACCEPTED)

* One upload at a time. MISSION_COUNT or CLEAR_ALL from anyone else while it
  runs is refused with MAV_MISSION_DENIED; the uploader itself may restart it.
  "The uploader" is its sysid/compid *and* its address (link and UDP source):
  two ground stations with the same ids (255/190 is both QGC's and MAVProxy's
  default) cannot interleave items into one mission; the second is DENIED, and
  its items are ignored. Replies go to the address the request came from, so
  the refusal does not end the first station's transfer.
* An item out of sequence or a duplicate is ignored and the expected one is
  re-requested; for a duplicate, only if that request went out at least
  ``item_s / 5`` ago (a duplicate answering our own re-request, as MAVProxy
  sends them, must not start a storm of requests and duplicates).
* No item within ``item_s`` (250 ms): re-request, up to ``retries`` (5) times,
  then MISSION_ACK(OPERATION_CANCELLED).
* A complete mission is checked before it is stored (``check``, run on ``executor``
  off the event loop; the daemon checks that its path can be built within the
  path-build budget, see :mod:`.pathcheck`). Until the check answers the upload
  still counts as in progress (others are DENIED), then the ACK goes out.
* Any refusal (unsupported command or frame, bad value, global item before the
  origin is known, a path that cannot be built or is over budget, store failure)
  ends the transfer with a MISSION_ACK naming
  the result plus a STATUSTEXT saying why; the active mission is untouched.
* Floods of MISSION_CLEAR_ALL and MISSION_SET_CURRENT cost no control ticks: a
  clear of an empty mission is acknowledged without a store write, and set-current
  switches are stored and rebuilt at most once per ``SET_CURRENT_INTERVAL_S``
  (0.25 s), the latest winning (finding 4 of issue 10: at 50/s each did two fsyncs
  and a path rebuild, 44 missed ticks in 10 s).
* No store write runs on the caller's thread when ``save_executor`` is given (the
  daemon: a worker thread): writes are coalesced (one in flight, the newest waiting),
  and what follows a write runs from ``poll`` once it is done, in request order. An
  upload is switched to and ACKed only once it is on disk (and counts as in progress
  until then); a set-current is switched to and answered at once, as ArduPilot
  answers it, and stored right after (a failed write is reported by STATUSTEXT).
* The final ACK is repeated if the uploader re-sends its last item (the ACK was
  lost) within ``default_s * (retries + 1)`` of completion.

Download answers MISSION_REQUEST_LIST with MISSION_COUNT and every
MISSION_REQUEST(_INT) from the mission snapshot the requester's list started
from, so a download that straddles an upload still returns one whole mission.
Only mission_type MISSION is served; fence and rally get MAV_MISSION_UNSUPPORTED.

Global waypoints are converted to ENU around the autopilot's origin at upload
time. If the origin later moves by more than 1 cm (an EKF origin reset, or a
different origin after a restart), ``poll`` re-converts the mission from its
stored latitudes/longitudes, persists it and hands it to ``on_mission``, so the
rover still drives to the same places on Earth; a mission that no longer fits
within MAX_RANGE_M of the new origin keeps its items but drives nothing.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..statefiles import LatestWriter
from ..transports.base import GlobalOrigin
from .model import (
    EMPTY_MISSION,
    ORIGIN_TOLERANCE_M,
    Mission,
    MissionItem,
    MissionRejectedError,
    build_mission,
    check_item_kind,
    needs_origin_recorded,
    origin_moved_m,
    reconvert,
    with_origin,
)
from .protocol import (
    CMD_DO_SET_MISSION_CURRENT,
    MAX_ITEMS,
    MISSION_TYPE_ALL,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    RESULT_ERROR,
    RESULT_INVALID_PARAM5_X,
    RESULT_INVALID_SEQUENCE,
    RESULT_NO_SPACE,
    RESULT_OPERATION_CANCELLED,
    RESULT_UNSUPPORTED,
    AmbiguousScaleError,
    MavMessage,
    ReplyLink,
    TransferTimeouts,
    decode_items,
    is_mission_type,
    raw_item_from_message,
    result_name,
)
from .store import MissionStore, MissionStoreError

__all__ = ["MissionServer"]

_log = logging.getLogger(__name__)

Peer = tuple[int, int]  # (sysid, compid) of a client
#: At most one set-current is stored and rebuilt into a path per this interval [s];
#: later ones in a burst are answered at once and applied when it is over.
SET_CURRENT_INTERVAL_S = 0.25
_STATUSTEXT_LEN = 50


class _Reply:
    """A link as seen by one sender: replies go to that sender's address only (where
    the link can address one, ``MavlinkLink.send_to``), and it names the origin."""

    __slots__ = ("link", "source")

    def __init__(self, link: ReplyLink, source: object) -> None:
        self.link, self.source = link, source

    @property
    def origin(self) -> tuple[int, object]:
        return id(self.link), self.source

    def send(self, msg: MavMessage) -> None:
        send_to = getattr(self.link, "send_to", None)
        if send_to is not None and self.source is not None:
            send_to(msg, self.source)
        else:
            self.link.send(msg)


@dataclass(slots=True)
class _Upload:
    peer: Peer
    link: _Reply
    count: int
    deadline_s: float
    retries_left: int
    last_request_s: float
    items: list[MissionItem] = field(default_factory=list)
    int_form: list[bool] = field(default_factory=list)
    legacy: bool = False  # the uploader answers with MISSION_ITEM: request in kind

    @property
    def expected(self) -> int:
        return len(self.items)


@dataclass(slots=True)
class _Checking:
    """A complete upload whose mission is being checked (see ``check``)."""

    upload: _Upload
    mission: Mission
    future: Future[tuple[int, str] | None]


@dataclass(frozen=True, slots=True)
class _Saving:
    """A store write in flight, and what follows it (see ``_save_then``)."""

    mission: Mission
    future: Future[None]
    done: Callable[[MissionStoreError | None], Mission | None]
    upload: tuple[Peer, ReplyLink] | None  # the uploader waiting for its ACK, if any


@dataclass(frozen=True, slots=True)
class _Done:
    count: int
    result: int
    at_s: float


class MissionServer:
    """Serves the mission protocol on (system_id, component_id).

    Args:
        store: where the active mission is persisted; loaded here at construction
            (a corrupt store raises :class:`MissionStoreError`).
        origin: returns the autopilot's GPS_GLOBAL_ORIGIN, or None while unknown.
        on_mission: called after an upload completes, a clear, or a set-current,
            with the new mission (already persisted), and from ``poll`` when the
            origin moved under a global mission (re-converted, see below). Not
            called for the mission loaded at start-up: read :attr:`current`.
        clock: monotonic time [s] for timeouts.
        system_id: our MAVLink system id.
        component_id: our MAVLink component id (191, ONBOARD_COMPUTER).
        timeouts: the mission guide's timeouts and retries.
        check: called with a complete upload's mission before it is stored; returns
            None to accept it or (MISSION_ACK result, reason) to refuse it.
        executor: where ``check`` runs (the daemon's worker process: it may take
            tens of milliseconds); None = inline, answered at once.
        save_executor: where the store writes run (the daemon: a worker thread, as an
            fsync can take tens of milliseconds on an SD card); None = inline. Writes
            are coalesced (a write waiting behind the one in flight is replaced by a
            newer one); what follows a write (the switch, the ACK, ``on_mission``)
            happens once it is done, from ``poll``, in the order of the requests.
    """

    def __init__(
        self,
        *,
        store: MissionStore,
        origin: Callable[[], GlobalOrigin | None],
        on_mission: Callable[[Mission], None],
        clock: Callable[[], float],
        system_id: int = 1,
        component_id: int = 191,
        timeouts: TransferTimeouts | None = None,
        check: Callable[[Mission], tuple[int, str] | None] | None = None,
        executor: Executor | None = None,
        save_executor: Executor | None = None,
        refuse_changes: str | None = None,
    ) -> None:
        self._store = store
        self._writer: LatestWriter[Mission] = LatestWriter(store.save, save_executor)
        self._saving: list[_Saving] = []  # writes in flight, oldest first
        # Each change asked for gets a generation; the active mission is replaced only
        # by a newer one (a set-current applied at once is not undone by an upload whose
        # write, asked for before it, finishes after it).
        self._generations = itertools.count(1)
        self._current_gen = 0
        self._origin = origin
        self._on_mission = on_mission
        self._clock = clock
        self._ids = (system_id, component_id)
        self._timeouts = timeouts or TransferTimeouts()
        self.refuse_changes = refuse_changes
        self._current: Mission | None = None if refuse_changes else store.load()
        self._upload: _Upload | None = None
        self._check = check
        self._executor = executor
        self._checking: _Checking | None = None
        self._pending_current: Mission | None = None  # a set-current not yet applied
        self._current_applied_s = -math.inf
        self._done: dict[Peer, _Done] = {}
        self._downloads: dict[Peer, tuple[Mission, float]] = {}
        self._text_ids = itertools.cycle(range(1, 65536))
        self._handlers: dict[str, Callable[[MavMessage, _Reply, Peer], None]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
        }

    @property
    def current(self) -> Mission | None:
        """The active mission (None if none was ever stored)."""
        return self._current

    def show(self, mission: Mission) -> None:
        """Serve ``mission`` to downloads (``refuse_changes``: the daemon follows another
        source's mission and shows it here); nothing is stored or handed on."""
        self._current = mission

    def _refused(self, link: ReplyLink, peer: Peer, what: str) -> bool:
        """With ``refuse_changes``: refuse ``what`` (DENIED, STATUSTEXT why); True if so."""
        if self.refuse_changes is None:
            return False
        self._text(link, f"mission {what} refused: {self.refuse_changes}")
        self._ack(link, peer, RESULT_DENIED)
        return True

    @property
    def upload_in_progress(self) -> bool:
        """True while an upload is running (or its mission is being checked or stored)."""
        return self._upload is not None or self._checking is not None or any(
            s.upload is not None for s in self._saving)

    @property
    def saves_pending(self) -> int:
        """Store writes requested whose outcome has not been handled yet."""
        return len(self._saving)

    # ------------------------------------------------------------------ storing

    def _save_then(self, mission: Mission, done: Callable[[MissionStoreError | None],
                                                          Mission | None],
                   upload: tuple[Peer, ReplyLink] | None = None) -> bool | None:
        """Store ``mission`` off the event loop, then ``done(error)``.

        ``done`` returns the mission to hand to ``on_mission`` (None: nothing to hand
        on); of several writes finished together only the newest is handed on.

        Returns:
            True or False if the write finished at once (an inline store): it
            succeeded or failed; None while it runs.
        """
        future = self._writer.submit(mission)
        self._saving.append(_Saving(mission, future, done, upload))
        self._finish_saves()
        if not future.done():
            return None
        return future.exception() is None

    def _finish_saves(self) -> None:
        """Run what follows every write that has finished, oldest first."""
        handed: Mission | None = None
        while self._saving and self._saving[0].future.done():
            saving = self._saving.pop(0)
            exc = saving.future.exception()
            error = None if exc is None else (
                exc if isinstance(exc, MissionStoreError)
                else MissionStoreError(f"{self._store.path}: cannot save the mission: {exc}"))
            handed = saving.done(error) or handed
        if handed is not None:
            self._on_mission(handed)

    def _switch(self, mission: Mission, generation: int) -> bool:
        """Make ``mission`` the active one unless a newer change already is; True if so."""
        if generation < self._current_gen:
            return False
        self._current, self._current_gen = mission, generation
        return True

    @property
    def _latest(self) -> Mission | None:
        """The newest mission asked for: being stored, else the active one."""
        return self._saving[-1].mission if self._saving else self._current

    # ------------------------------------------------------------------ dispatch

    def handle(self, msg: MavMessage, link: ReplyLink) -> None:
        """Process one received message (ignored unless mission protocol for us)."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        if (getattr(msg, "target_system", None), getattr(msg, "target_component", None)) != (
            self._ids
        ):
            return
        reply = _Reply(link, getattr(link, "source", None))
        handler(msg, reply, (msg.get_srcSystem(), msg.get_srcComponent()))

    def poll(self, now: float) -> None:
        """Run timeouts: re-request a missing item, or cancel after the retries; answer an
        upload whose check has finished; finish the store writes that are done."""
        self._finish_saves()
        self._answer_check(now)
        self._apply_pending_current(now)
        up = self._upload
        if up is not None and now >= up.deadline_s:
            if up.retries_left > 0:
                up.retries_left -= 1
                self._request(up, now)
            else:
                self._upload = None
                self._finish(up.link, up.peer, up.count, RESULT_OPERATION_CANCELLED, now,
                             f"mission upload timed out at item {up.expected}")
        if self.refuse_changes is None:  # (a followed mission is the follower's to convert)
            self._follow_origin()
        horizon = self._timeouts.default_s * (self._timeouts.retries + 1)
        self._done = {p: d for p, d in self._done.items() if now - d.at_s < horizon}
        self._downloads = {p: d for p, d in self._downloads.items() if now - d[1] < horizon}

    def _follow_origin(self) -> None:
        """Place the mission around the autopilot's origin when it moves (an EKF origin
        reset, the new origin a rebooted autopilot sets where it stands, or a different
        origin after a restart than at upload time), so the rover still drives to the
        same places on Earth; and record the first origin heard for a local mission
        accepted before it was known."""
        mission, origin = self._latest, self._origin()
        if mission is None or origin is None:
            return
        if needs_origin_recorded(mission):
            self._record_origin(with_origin(mission, origin))
            return
        moved_m = origin_moved_m(mission, origin)
        if moved_m <= ORIGIN_TOLERANCE_M:
            return
        updated = reconvert(mission, origin)
        _log.warning("event=mission_reconverted origin_moved_m=%.2f waypoints=%d", moved_m,
                     len(updated.waypoints_enu))

        generation = next(self._generations)

        def saved(error: MissionStoreError | None) -> Mission | None:
            if error is not None:  # still drive the right places; retried at restart
                _log.error("event=mission_origin_update_failed error=%r", str(error))
            return updated if self._switch(updated, generation) else None

        self._save_then(updated, saved)

    def _record_origin(self, recorded: Mission) -> None:
        """Store ``recorded`` (the same waypoints, its origin now known) and make it the
        active mission without handing it on: nothing the rover drives changed."""
        _log.info("event=mission_origin_recorded lat=%.7f lon=%.7f", recorded.origin_lat_deg,
                  recorded.origin_lon_deg)
        generation = next(self._generations)

        def saved(error: MissionStoreError | None) -> Mission | None:
            if error is not None:  # recorded again at the next poll after a restart
                _log.error("event=mission_origin_update_failed error=%r", str(error))
            self._switch(recorded, generation)
            return None

        self._save_then(recorded, saved)

    # ------------------------------------------------------------------ upload

    def _on_count(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        now = self._clock()
        if not is_mission_type(msg.mission_type):
            self._ack(link, peer, RESULT_UNSUPPORTED, msg.mission_type)
            return
        if self._refused(link, peer, "upload"):
            return
        if self._busy_for(peer, link):
            self._text(link, "mission: another upload is in progress")
            self._ack(link, peer, RESULT_DENIED)
            return
        count = int(msg.count)
        if count > MAX_ITEMS:
            self._text(link, f"mission: at most {MAX_ITEMS} items")
            self._ack(link, peer, RESULT_NO_SPACE)
            return
        self._done.pop(peer, None)
        self._checking = None  # the uploader restarts: the mission being checked is not wanted
        if count == 0:
            self._upload = None
            if self._is_empty():  # cleared already: acknowledged without a store write
                self._finish(link, peer, 0, RESULT_ACCEPTED, now, None)
                return
            self._replace(link, peer, EMPTY_MISSION, count, now)
            return
        # A repeated COUNT from the uploader (our first request was lost) restarts it.
        up = _Upload(peer, _as_reply(link), count, now, self._timeouts.retries, now)
        self._upload = up
        self._request(up, now)

    def _on_item(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        now = self._clock()
        up = self._upload
        if up is None or up.peer != peer or up.link.origin != _origin(link):
            if up is None or up.peer != peer:
                self._repeat_final_ack(msg, link, peer)
            return  # (an item from the same ids at another address is not the uploader's)
        if not is_mission_type(msg.mission_type):
            return
        if msg.seq != up.expected:
            ahead = msg.seq > up.expected
            if ahead or now - up.last_request_s >= self._timeouts.item_s / 5:
                self._request(up, now)
            return
        item = raw_item_from_message(msg)
        problem = check_item_kind(item)
        if problem is not None:
            self._upload = None
            self._finish(link, peer, up.count, problem.result, now, problem.reason)
            return
        up.items.append(item)
        up.int_form.append(msg.get_type() == "MISSION_ITEM_INT")
        up.legacy = msg.get_type() == "MISSION_ITEM"
        up.retries_left = self._timeouts.retries
        if up.expected < up.count:
            self._request(up, now)
            return
        self._upload = None
        self._complete(up, now)

    def _complete(self, up: _Upload, now: float) -> None:
        try:
            items, scale = decode_items(up.items, up.int_form)
            mission = build_mission(items, self._origin(), scale)
        except AmbiguousScaleError as exc:
            self._finish(up.link, up.peer, up.count, RESULT_INVALID_PARAM5_X, now, str(exc))
            return
        except MissionRejectedError as exc:
            self._finish(up.link, up.peer, up.count, exc.result, now, exc.reason)
            return
        if self._check is None:
            self._replace(up.link, up.peer, mission, up.count, now)
            return
        future: Future[tuple[int, str] | None]
        if self._executor is None:
            future = Future()
            try:
                future.set_result(self._check(mission))
            except Exception as exc:  # reported as the upload's refusal
                future.set_exception(exc)
        else:
            future = self._executor.submit(self._check, mission)
        self._checking = _Checking(up, mission, future)
        self._answer_check(now)

    def _answer_check(self, now: float) -> None:
        """Store and ACK a checked mission, or refuse it, once its check has finished."""
        checking = self._checking
        if checking is None or not checking.future.done():
            return
        self._checking = None
        up = checking.upload
        try:
            problem = checking.future.result()
        except Exception as exc:  # a failed check refuses, never ends the daemon
            _log.error("event=mission_check_failed error=%r", exc, exc_info=exc)
            problem = (RESULT_ERROR, f"path check failed: {type(exc).__name__}")
        if problem is not None:
            self._finish(up.link, up.peer, up.count, problem[0], now, problem[1])
            return
        self._replace(up.link, up.peer, checking.mission, up.count, now)

    def _replace(self, link: ReplyLink, peer: Peer, mission: Mission, count: int,
                 now: float) -> None:
        """Persist, switch, acknowledge, notify (in that order; the write off the loop)."""
        self._pending_current = None  # a set-current for the replaced mission is void
        generation = next(self._generations)

        def saved(error: MissionStoreError | None) -> Mission | None:
            if error is not None:
                self._finish(link, peer, count, RESULT_ERROR, self._clock(), str(error))
                return None
            switched = self._switch(mission, generation)
            self._finish(link, peer, count, RESULT_ACCEPTED, self._clock(), None)
            return mission if switched else None

        self._save_then(mission, saved, upload=(peer, link))

    def _finish(self, link: ReplyLink, peer: Peer, count: int, result: int, now: float,
                reason: str | None) -> None:
        self._done[peer] = _Done(count, result, now)
        if reason is not None:  # before the ACK, so a client has it when the ACK ends its transfer
            self._text(link, f"mission {result_name(result)[12:].lower()}: {reason}")
        self._ack(link, peer, result)

    def _repeat_final_ack(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        done = self._done.get(peer)
        if done is not None and done.count > 0 and msg.seq == done.count - 1:
            self._ack(link, peer, done.result)

    def _request(self, up: _Upload, now: float) -> None:
        make = (
            mavlink2.MAVLink_mission_request_message
            if up.legacy
            else mavlink2.MAVLink_mission_request_int_message
        )
        up.link.send(make(up.peer[0], up.peer[1], up.expected, 0))
        up.last_request_s = now
        up.deadline_s = now + self._timeouts.item_s

    def _is_empty(self) -> bool:
        return ((self._current is None or self._current.is_empty)
                and self._pending_current is None)

    def _busy_for(self, peer: Peer, link: ReplyLink) -> bool:
        """An upload runs (or is being checked) for another sender: other ids, or the
        same ids from another address."""
        up = self._upload or (self._checking.upload if self._checking is not None else None)
        if up is not None:
            return up.peer != peer or up.link.origin != _origin(link)
        return any(s.upload is not None and (s.upload[0] != peer or _origin(s.upload[1])
                                             != _origin(link)) for s in self._saving)

    # ------------------------------------------------------------------ download

    def _on_request_list(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        if not is_mission_type(msg.mission_type):
            self._ack(link, peer, RESULT_UNSUPPORTED, msg.mission_type)
            return
        snapshot = self._current or EMPTY_MISSION
        self._downloads[peer] = (snapshot, self._clock())
        link.send(mavlink2.MAVLink_mission_count_message(peer[0], peer[1], len(snapshot.items), 0))

    def _on_request(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        if not is_mission_type(msg.mission_type):
            self._ack(link, peer, RESULT_UNSUPPORTED, msg.mission_type)
            return
        held = self._downloads.get(peer)
        snapshot = held[0] if held is not None else (self._current or EMPTY_MISSION)
        if not 0 <= msg.seq < len(snapshot.items):
            self._ack(link, peer, RESULT_INVALID_SEQUENCE)
            return
        self._downloads[peer] = (snapshot, self._clock())
        item = snapshot.items[msg.seq]
        if msg.get_type() == "MISSION_REQUEST":
            link.send(item.to_float_message(peer[0], peer[1]))
        else:
            link.send(item.to_message(peer[0], peer[1], local_scale=snapshot.local_int_scale))

    def _on_ack(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        self._downloads.pop(peer, None)
        up = self._upload
        if (up is not None and up.peer == peer and up.link.origin == _origin(link)
                and msg.type != RESULT_ACCEPTED):
            self._upload = None  # the uploader gave up: drop its partial mission

    # ------------------------------------------------------------------ clear, set current

    def _on_clear(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        if not (is_mission_type(msg.mission_type) or msg.mission_type == MISSION_TYPE_ALL):
            self._ack(link, peer, RESULT_UNSUPPORTED, msg.mission_type)
            return
        if self._refused(link, peer, "clear"):
            return
        if self._busy_for(peer, link):
            self._text(link, "mission: another upload is in progress")
            self._ack(link, peer, RESULT_DENIED)
            return
        self._upload = None
        self._checking = None
        if self._is_empty():
            self._ack(link, peer, RESULT_ACCEPTED)  # cleared already: nothing to store again
            return
        self._replace(link, peer, EMPTY_MISSION, 0, self._clock())

    def _on_set_current(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        self._set_current(int(msg.seq), link)

    def _on_command(self, msg: MavMessage, link: ReplyLink, peer: Peer) -> None:
        if msg.command != CMD_DO_SET_MISSION_CURRENT:
            return
        param1 = float(msg.param1)
        # NaN, inf or a fraction is no item number: refused (DENIED), as a missing item is.
        seq = int(param1) if math.isfinite(param1) and param1 == int(param1) else -1
        ok = self._set_current(seq, link)
        result = mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED
        link.send(mavlink2.MAVLink_command_ack_message(
            CMD_DO_SET_MISSION_CURRENT, result, 0, 0, peer[0], peer[1]))

    def _set_current(self, seq: int, link: ReplyLink) -> bool:
        """Switch the start item; answer MISSION_CURRENT either way. True if switched.

        A flood costs no more than one switch per SET_CURRENT_INTERVAL_S: the same
        item again is a no-op, and a switch within the interval after the last one
        is answered at once but stored and handed on (a path rebuild) by ``poll``
        when the interval is over, the latest one winning.
        """
        mission = self._pending_current or self._latest or EMPTY_MISSION
        if self.refuse_changes is not None:
            self._text(link, f"mission set-current refused: {self.refuse_changes}")
            self._send_current(link, mission)
            return False
        try:
            updated = mission.with_start(seq)
        except MissionRejectedError as exc:
            self._text(link, f"mission set-current refused: {exc}")
            self._send_current(link, mission)
            return False
        if updated != mission and self._clock() - self._current_applied_s < SET_CURRENT_INTERVAL_S:
            self._pending_current = updated  # answered now, applied by poll
        elif updated != mission:
            self._pending_current = None
            self._apply_current(updated, link)
        self._send_current(link, updated)
        return True

    def _apply_current(self, updated: Mission, link: ReplyLink | None) -> None:
        """Switch to a set-current at once (it is answered at once) and store it.

        The write runs off the event loop like every other; a set-current is not an
        upload, so its answer does not wait for it (a ground station reads the
        current item from MISSION_CURRENT, which the daemon also repeats at 1 Hz).
        A failed write is reported (STATUSTEXT, log); the switch stands until a
        restart, as for an origin follow.
        """
        self._current_applied_s = self._clock()
        self._switch(updated, next(self._generations))
        self._on_mission(updated)

        def saved(error: MissionStoreError | None) -> None:
            if error is not None:
                if link is not None:
                    self._text(link, f"mission set-current not stored: {error}")
                _log.error("event=mission_set_current_failed error=%r", str(error))

        self._save_then(updated, saved)

    def _apply_pending_current(self, now: float) -> None:
        pending = self._pending_current
        if pending is not None and now - self._current_applied_s >= SET_CURRENT_INTERVAL_S:
            self._pending_current = None
            self._apply_current(pending, None)

    # ------------------------------------------------------------------ replies

    def _send_current(self, link: ReplyLink, mission: Mission) -> None:
        link.send(mavlink2.MAVLink_mission_current_message(mission.start_seq, len(mission.items)))

    def _ack(self, link: ReplyLink, peer: Peer, result: int, mission_type: int = 0) -> None:
        link.send(mavlink2.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type))

    def _text(self, link: ReplyLink, text: str) -> None:
        """A STATUSTEXT (WARNING), split into 50-byte chunks sharing one id."""
        data = text.encode("utf-8", "replace")
        chunks = [data[i : i + _STATUSTEXT_LEN] for i in range(0, len(data), _STATUSTEXT_LEN)]
        text_id = next(self._text_ids) if len(chunks) > 1 else 0
        for index, chunk in enumerate(chunks):
            link.send(mavlink2.MAVLink_statustext_message(
                mavlink2.MAV_SEVERITY_WARNING, chunk, text_id, index))


def _as_reply(link: ReplyLink) -> _Reply:
    return link if isinstance(link, _Reply) else _Reply(link, None)


def _origin(link: ReplyLink) -> tuple[int, object]:
    return _as_reply(link).origin
