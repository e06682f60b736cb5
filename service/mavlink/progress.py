"""Mission progress as a ground station shows it: MISSION_CURRENT and MISSION_ITEM_REACHED.

The daemon drives its missions itself, so it reports their progress as an
autopilot reports its own, from its component (1/191), on the links it is given
(the daemon gives it its ground-station link, not the autopilot's):

* MISSION_CURRENT once a second and at once on any change: ``seq`` is the item
  being driven to, numbered as ground stations number items (the mission seq: an
  ArduPilot home item is 0); ``total`` is the last item's seq (the spec's "on the
  last item, sequence == total"), 65535 without a mission; ``mission_state``
  NO_MISSION, NOT_STARTED (loaded, never tracked), ACTIVE (tracking), PAUSED
  (stopped or disengaged part-way), COMPLETE (arrived at the last waypoint);
  ``mission_mode`` 1 while the vehicle is in GUIDED (the mode in which the daemon
  runs missions), 2 in any other mode, 0 while unknown.
* MISSION_ITEM_REACHED(seq) once per waypoint, in order, when the rover reaches it
  (within its acceptance radius), with a STATUSTEXT ``neurotrack: reached item 3``
  (``neurotrack: reached item 3, holding 5 s`` at a waypoint with a hold), as
  ArduPilot says "Reached waypoint #3".

:class:`MissionProgress` is a plain class fed once per tick with what the tick
found (:meth:`update`); it sends through the same links as the telemetry.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

from .telemetry import SEVERITY_INFO, TelemetryLink

__all__ = ["MissionProgress", "MissionView", "Progress"]

NO_MISSION_TOTAL = 0xFFFF  # MISSION_CURRENT.total without a mission (UINT16_MAX, per spec)
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5
MISSION_MODE_UNKNOWN = 0
MISSION_MODE_IN_MISSION = 1
MISSION_MODE_SUSPENDED = 2
PERIOD_S = 1.0


@dataclass(frozen=True, slots=True)
class MissionView:
    """What progress needs to know of the mission being driven.

    Attributes:
        items: how many items it has (0: none).
        waypoint_seqs: the seq of each waypoint the daemon drives, in order.
        start_index: index into ``waypoint_seqs`` of the first one to drive.
        hold_s: each waypoint's hold time [s] (0: none).
    """

    items: int = 0
    waypoint_seqs: tuple[int, ...] = ()
    start_index: int = 0
    hold_s: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class Progress:
    """One MISSION_CURRENT's fields."""

    seq: int
    total: int
    mission_state: int
    mission_mode: int


class MissionProgress:
    """Reports a mission's progress (see the module docstring).

    Args:
        links: where to send (the daemon's MAVLink links).
        send_text: sends a STATUSTEXT on every link (the telemetry's, so texts share
            one chunking and one id sequence).
        period_s: MISSION_CURRENT's period while nothing changes [s].
    """

    def __init__(self, links: Sequence[TelemetryLink],
                 send_text: Callable[[str, int], None], period_s: float = PERIOD_S) -> None:
        self.links = list(links)
        self._send_text = send_text
        self.period_s = period_s
        self.view = MissionView()
        self._started = False
        self._announced = -1  # index of the last waypoint announced as reached
        self._last: Progress | None = None
        self._next_s = -math.inf
        self.reached_sent = 0

    def set_mission(self, view: MissionView) -> None:
        """A mission was loaded (or cleared): progress starts again from its start."""
        self.view = view
        self._started = False
        self._announced = view.start_index - 1

    def update(self, now: float, *, tracking: bool, waypoint_index: int | None,
               reached_index: int | None, complete: bool, guided: bool | None) -> Progress:
        """Take one tick's findings; sends what changed and the 1 Hz MISSION_CURRENT.

        Args:
            now: clock time [s].
            tracking: the daemon is tracking the mission.
            waypoint_index: the waypoint being driven to (index into the mission's).
            reached_index: the last waypoint reached (index), None if none yet.
            complete: the mission ended at its last waypoint.
            guided: the vehicle is in GUIDED (None: unknown).
        """
        self._started = self._started or tracking
        if reached_index is not None:
            self._announce_reached(reached_index)
        current = self.current(waypoint_index, complete, guided, tracking)
        if current != self._last or now >= self._next_s:
            self._last, self._next_s = current, now + self.period_s
            self._send(lambda mav: mav.mission_current_encode(
                current.seq, current.total, current.mission_state, current.mission_mode))
        return current

    def current(self, waypoint_index: int | None, complete: bool, guided: bool | None,
                tracking: bool) -> Progress:
        """MISSION_CURRENT's fields for the mission as it stands."""
        view = self.view
        mode = (MISSION_MODE_UNKNOWN if guided is None
                else MISSION_MODE_IN_MISSION if guided else MISSION_MODE_SUSPENDED)
        if view.items == 0:
            return Progress(0, NO_MISSION_TOTAL, MISSION_STATE_NO_MISSION, mode)
        seqs = view.waypoint_seqs
        if complete and seqs:
            index = len(seqs) - 1
        elif waypoint_index is not None:
            index = waypoint_index
        else:  # not driving: the next one not yet reached
            index = max(self._announced + 1, view.start_index)
        seq = seqs[min(index, len(seqs) - 1)] if seqs else 0
        state = (MISSION_STATE_COMPLETE if complete
                 else MISSION_STATE_ACTIVE if tracking
                 else MISSION_STATE_PAUSED if self._started
                 else MISSION_STATE_NOT_STARTED)
        return Progress(seq, view.items - 1, state, mode)

    def _announce_reached(self, reached_index: int) -> None:
        view = self.view
        while self._announced < min(reached_index, len(view.waypoint_seqs) - 1):
            self._announced += 1
            seq = view.waypoint_seqs[self._announced]
            self._send(partial(_reached, seq=seq))
            self.reached_sent += 1
            hold = view.hold_s[self._announced] if self._announced < len(view.hold_s) else 0.0
            wait = f", holding {hold:g} s" if hold > 0.0 else ""
            self._send_text(f"neurotrack: reached item {seq}{wait}", SEVERITY_INFO)

    def _send(self, make: Callable[[Any], Any]) -> None:
        for link in self.links:
            link.send(make(link.mav))


def _reached(mav: Any, seq: int) -> Any:
    return mav.mission_item_reached_encode(seq)
