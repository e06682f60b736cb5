"""Following the autopilot's own mission (``mission.source: autopilot``).

The operator plans and uploads as usual, to the autopilot (QGroundControl, Mission
Planner, MAVProxy ``wp load``); the daemon downloads that mission from 1/1 with the
mission protocol (:class:`~.client.DownloadTransfer`) and drives it. What ArduPilot
Rover announces decides how a change is noticed (measured on its SITL,
docs/PROTOCOL_NOTES.md): MISSION_CURRENT at 1 Hz on every link with ``seq``,
``total`` and ``mission_state`` but no mission id (its ``mission_id`` extension is
0), MISSION_COUNT without an ``opaque_id``, and the MISSION_ACK of an upload only to
the uploader's link. So a change of ``total`` starts a download at once, and
otherwise the mission is downloaded every :data:`POLL_S` (3 s): a change that keeps
the item count (a waypoint moved) is noticed within ``POLL_S`` plus one download
(the issue's bound: 5 s). A change of ``seq`` alone (a ground station's "set current
waypoint") restarts the mission from that item.

A download is compared with the last one item by item; only a different mission is
handed on. ArduPilot refuses a download while another link uploads
(MISSION_ACK DENIED to the downloader, measured), so a download never returns half
an upload; a refused or failed download is tried again after :data:`RETRY_S` and
keeps the mission already followed. A mission the daemon cannot drive (a command it
does not honour, an unbuildable path) is handed on as "nothing to drive" with the
reason, never partly: the autopilot's mission is the operator's plan, and the
daemon drives all of it or none.

Item 0 of an ArduPilot mission is its home (a global NAV_WAYPOINT the autopilot
fills in itself): stored, shown on download, never driven, as ArduPilot treats it.
The mission starts at the autopilot's current item (MISSION_CURRENT.seq), as
ArduPilot's AUTO would resume it; home maps to the first waypoint.

A plain state machine: ``handle(msg)`` for every message from the autopilot link,
``poll(now)`` at the mission poll rate; the build and the path check run on the
``executor`` (the daemon's worker process, :mod:`..worker`), never on the event loop.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass

from ..transports.base import GlobalOrigin
from .client import DownloadTransfer
from .model import (
    EMPTY_MISSION,
    ORIGIN_TOLERANCE_M,
    Mission,
    MissionRejectedError,
    build_mission,
    origin_moved_m,
)
from .protocol import (
    RESULT_DENIED,
    MavMessage,
    MissionItem,
    TransferTimeouts,
    choose_reply_scale,
)

__all__ = ["NOT_YET", "POLL_S", "RETRY_S", "AutopilotMission", "Followed"]

_log = logging.getLogger(__name__)

NOT_YET = "the autopilot's mission has not been downloaded yet"
POLL_S = 3.0  # a download at least this often (real seconds)
RETRY_S = 1.0  # after a refused or failed download
MISSION_CURRENT = "MISSION_CURRENT"


@dataclass(frozen=True, slots=True)
class Followed:
    """What the follower hands on.

    Attributes:
        mission: the mission to drive (``EMPTY_MISSION`` when there is nothing to drive).
        reason: why there is nothing to drive (None when there is a mission).
        first: the first mission found since the daemon started (the restart rules
            treat it as the stored mission; every later one is commanded).
        needs_origin: nothing to drive only because global waypoints wait for the
            autopilot's origin (GPS_GLOBAL_ORIGIN): built again once it is known.
    """

    mission: Mission
    reason: str | None
    first: bool
    needs_origin: bool = False


class AutopilotMission:
    """Downloads and follows the autopilot's mission (see the module docstring).

    Args:
        send: sends one message on the autopilot link (packed with our ids).
        clock: monotonic real time [s] (the autopilot's timeouts are in real time).
        origin: the autopilot's GPS_GLOBAL_ORIGIN, or None while unknown.
        on_mission: called with every change (a new mission, a new start, nothing
            to drive and why).
        check: the daemon's path check (None: drivable, else (result, reason)).
        executor: where the build and the check run (None: inline).
        own_ids: our (sysid, compid).
        autopilot: the autopilot's (sysid, compid).
        on_waiting: called, before any mission was handed on, with why there is none
            yet each time that changes (a download refused or unanswered: an
            autopilot that holds no missions says nothing, and the operator must see
            why nothing happens).
    """

    def __init__(self, *, send: Callable[[MavMessage], None], clock: Callable[[], float],
                 origin: Callable[[], GlobalOrigin | None],
                 on_mission: Callable[[Followed], None],
                 check: Callable[[Mission], tuple[int, str] | None] | None = None,
                 executor: Executor | None = None, own_ids: tuple[int, int] = (1, 191),
                 autopilot: tuple[int, int] = (1, 1),
                 on_waiting: Callable[[str], None] | None = None) -> None:
        self._send = send
        self._on_waiting = on_waiting
        self._clock = clock
        self._origin = origin
        self._on_mission = on_mission
        self._check = check
        self._executor = executor
        self._own, self._autopilot = own_ids, autopilot
        self._transfer: DownloadTransfer | None = None
        self._building: Future[Followed] | None = None
        self._items: tuple[MissionItem, ...] | None = None  # the last downloaded mission
        self._seq: int | None = None  # the autopilot's current item, last heard
        self._total: int | None = None
        self._next_s = -1.0  # when the next download may start
        self.current: Mission | None = None  # the mission handed on last (None: none yet)
        self.reason: str | None = NOT_YET
        self._needs_origin = False
        self.downloads = 0
        self.failures = 0
        self.changes = 0

    # ----------------------------------------------------------------- events

    def handle(self, msg: MavMessage) -> None:
        """Take one message from the autopilot link (others are ignored)."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self._autopilot:
            return
        if self._transfer is not None:
            self._transfer.handle(msg)
        if msg.get_type() == MISSION_CURRENT:
            self._on_current(int(msg.seq), int(getattr(msg, "total", 0)))

    def _on_current(self, seq: int, total: int) -> None:
        changed = self._total is not None and total != self._total
        self._total = total
        if changed:
            self._next_s = -1.0  # another mission: download it now (it brings its start)
        elif self._seq is not None and seq != self._seq:
            self._seq = seq
            self._restart_at(seq)  # the same mission from another item
        self._seq = seq

    def poll(self, now: float) -> None:
        """Run the download, its timeouts, and hand on a finished build."""
        self._finish_build()
        transfer = self._transfer
        if transfer is not None:
            transfer.poll(now)
            if transfer.outcome is not None:
                self._transfer = None
                self._downloaded(transfer, now)
            return
        if self._building is None and now >= self._next_s:
            self._start_download(now)
        elif self._building is None:
            self._follow_origin()

    # ----------------------------------------------------------------- downloads

    def _start_download(self, now: float) -> None:
        self._transfer = DownloadTransfer(send=self._send, clock=self._clock,
                                          own_ids=self._own, target=self._autopilot,
                                          timeouts=TransferTimeouts())
        self._transfer.start()
        self._next_s = now + POLL_S

    def _downloaded(self, transfer: DownloadTransfer, now: float) -> None:
        outcome = transfer.outcome
        assert outcome is not None
        if not outcome.ok:  # refused (an upload in progress), or no answer: try again soon
            self.failures += 1
            self._next_s = now + RETRY_S
            _log.info("event=autopilot_mission_download_failed reason=%r", outcome.reason)
            if self.current is None:
                self._waiting(f"{NOT_YET}: {outcome.reason}")
            return
        self.downloads += 1
        if outcome.items == self._items:
            return  # unchanged
        self._items = outcome.items
        self._build(outcome.items, self._seq)

    def _waiting(self, reason: str) -> None:
        if reason != self.reason:
            self.reason = reason
            if self._on_waiting is not None:
                self._on_waiting(reason)

    # ----------------------------------------------------------------- building

    def _build(self, items: tuple[MissionItem, ...], seq: int | None) -> None:
        first = self.current is None
        origin = self._origin()
        job = _Job(items, seq, origin, self._check, first)
        if self._executor is None:
            future: Future[Followed] = Future()
            future.set_result(job())
        else:
            future = self._executor.submit(job)
        self._building = future
        self._finish_build()

    def _finish_build(self) -> None:
        future = self._building
        if future is None or not future.done():
            return
        self._building = None
        try:
            followed = future.result()
        except Exception as exc:  # a failed build: nothing to drive, never a dead follower
            _log.error("event=autopilot_mission_build_failed error=%r", exc, exc_info=exc)
            followed = Followed(EMPTY_MISSION, f"the autopilot's mission could not be read: "
                                f"{type(exc).__name__}", self.current is None)
        self._hand_on(followed)
        if self._seq is not None:
            self._restart_at(self._seq)  # the current item moved while it was built

    def _hand_on(self, followed: Followed) -> None:
        self.current, self.reason = followed.mission, followed.reason
        self._needs_origin = followed.needs_origin
        self.changes += 1
        mission = followed.mission
        _log.info("event=autopilot_mission items=%d waypoints=%d start_seq=%d reason=%r",
                  len(mission.items), len(mission.waypoints_enu), mission.start_seq,
                  followed.reason)
        self._on_mission(followed)

    def _restart_at(self, seq: int) -> None:
        """The autopilot's current item changed: start the mission there."""
        mission = self.current
        if mission is None or mission.is_empty or self._building is not None:
            return
        try:
            moved = mission.with_start(seq)
        except MissionRejectedError:
            return  # an item we do not have (a download is under way): it will settle
        if moved.start_seq != mission.start_seq:
            self._hand_on(Followed(moved, None, False))

    def _follow_origin(self) -> None:
        """Rebuild when the autopilot's origin moved under a global mission (or arrived
        for one that waited for it)."""
        mission, origin, items = self.current, self._origin(), self._items
        if items is None or origin is None or mission is None:
            return
        if self._needs_origin or origin_moved_m(mission, origin) > ORIGIN_TOLERANCE_M:
            self._build(items, mission.start_seq if not mission.is_empty else self._seq)


@dataclass(frozen=True, slots=True)
class _Job:
    """Build and check one downloaded mission (pure and picklable: runs in a worker process)."""

    items: tuple[MissionItem, ...]
    seq: int | None
    origin: GlobalOrigin | None
    check: Callable[[Mission], tuple[int, str] | None] | None
    first: bool

    def __call__(self) -> Followed:
        if not self.items:
            return Followed(EMPTY_MISSION, "the autopilot has no mission", self.first)
        scale = choose_reply_scale(max((max(abs(it.x), abs(it.y)) for it in self.items
                                        if not it.is_global), default=0.0))
        try:
            mission = build_mission(self.items, self.origin, scale)
        except MissionRejectedError as exc:
            if self.origin is None and exc.result == RESULT_DENIED:  # waits for the origin
                return Followed(EMPTY_MISSION, "the autopilot's mission waits for its "
                                "origin (GPS_GLOBAL_ORIGIN)", self.first, needs_origin=True)
            return Followed(EMPTY_MISSION, f"the autopilot's mission is not drivable: "
                            f"{exc.reason}", self.first)
        if not mission.waypoint_seqs:
            return Followed(EMPTY_MISSION, "the autopilot's mission has no waypoint",
                            self.first)
        problem = None if self.check is None else self.check(mission)
        if problem is not None:
            return Followed(EMPTY_MISSION, f"the autopilot's mission is not drivable: "
                            f"{problem[1]}", self.first)
        if self.seq is not None:  # (an item past the end: from the first)
            with contextlib.suppress(MissionRejectedError):
                mission = mission.with_start(self.seq)
        return Followed(mission, None, self.first)
