"""When auto_engage may act, and when it must give up rather than fight the operator.

The rule (docs/MAVLINK.md, "Engagement"): auto_engage engages a *disarmed*
vehicle (select GUIDED, then arm), or completes arming one that is already in
GUIDED. It never changes the mode of an armed vehicle, and it never re-selects
GUIDED after the vehicle left it during the attempt: the safe reading of a mode
switch is that someone took the vehicle over.

With one exception, which is the autopilot itself starting. ArduPilot reports
INITIALISING while it starts, accepts (and reports) a mode set then, and when its
start-up ends applies its INITIAL_MODE (MANUAL), overwriting it; a moment later
the first reading of the RC mode switch can set a mode once more (seen on Rover
SITL: INITIALISING, MANUAL 1.3 s after boot, a GUIDED set then overwritten by
MANUAL 0.4 s later; docs/ARDUPILOT.md). So after INITIALISING was seen nothing is
sent until the vehicle has reported the same mode in every heartbeat for
:data:`STARTUP_SETTLE_S` (its start-up is over; it cannot be armed for tens of
seconds anyway; time, not a count, since the daemon asks for heartbeats at 10 Hz),
and a switch out of GUIDED back to another mode before that is the start-up's, not
a pilot's: the attempt goes on.
Any switch out of GUIDED after that is the pilot's.

:class:`EngagementWatch` sees every HEARTBEAT of one attempt (not only the ones
the retry loop happens to wake for), so a GUIDED -> MANUAL -> ... sequence
between two retries is never missed. Pure logic: no I/O, no clock.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

from neurotrack.link.ardupilot import INITIALISING

from ..transports.base import TransportError, VehicleStatus

#: After INITIALISING, the vehicle has come up once its heartbeats have reported one
#: mode for this long [s] (three heartbeats in a row at ArduPilot's default 1 Hz).
STARTUP_SETTLE_S = 2.0
#: The latest heartbeats the transport keeps for an attempt begun just after start-up.
STARTUP_SETTLE_HEARTBEATS = 40


class EngageRefusedError(TransportError):
    """engage() gave up so as not to fight the operator; the message says why."""


class EngageStep(enum.Enum):
    """What an engagement attempt does next."""

    WAIT = "wait"  # no heartbeat yet, or the vehicle is starting: send nothing
    SET_GUIDED = "set_guided"
    ARM = "arm"
    DONE = "done"


class EngagementWatch:
    """Follows one engagement attempt, heartbeat by heartbeat.

    Call :meth:`observe` with every :class:`VehicleStatus` (the one in force when
    the attempt starts first), then :meth:`next_step` before sending anything.
    """

    __slots__ = ("_last_mode", "_mode_since_s", "refusal", "seen_guided", "starting")

    def __init__(self) -> None:
        self.seen_guided = False
        self.starting = False  # INITIALISING seen, and the mode has not settled since
        self.refusal: str | None = None
        self._last_mode: str | None = None
        self._mode_since_s = 0.0  # stamp of the first heartbeat in the current mode

    def observe(self, status: VehicleStatus) -> None:
        """Take one heartbeat's status into account (the first refusal sticks)."""
        if self.refusal is not None:
            return
        self._count(status.mode_name, status.stamp_s)
        if status.mode_name == INITIALISING:
            self.starting = True
        elif status.armed and not status.guided:
            self.refusal = (
                f"the vehicle is armed in {status.mode_name}: auto_engage never changes "
                "the mode of an armed vehicle"
            )
        elif status.guided:
            self.seen_guided = True
        elif self.starting:
            self.seen_guided = False  # the start-up overwrote it: not a pilot
            if status.stamp_s - self._mode_since_s >= STARTUP_SETTLE_S:
                self.starting = False  # settled: from now on a switch is the pilot's
        elif self.seen_guided:
            self.refusal = (
                f"the vehicle left GUIDED for {status.mode_name} during engagement: "
                "auto_engage never re-selects GUIDED after the operator left it"
            )

    def begin(self, recent: Sequence[VehicleStatus]) -> None:
        """Start the attempt from the latest heartbeats (oldest first): if the vehicle was
        starting up among them, the attempt picks up its start-up from the last
        INITIALISING on (so an attempt begun just after INITIALISING still waits for the
        mode to settle); otherwise only the latest status counts."""
        starts = [i for i, s in enumerate(recent) if s.mode_name == INITIALISING]
        for status in recent[starts[-1]:] if starts else recent[-1:]:
            self.observe(status)

    def _count(self, mode: str, stamp_s: float) -> None:
        if mode != self._last_mode:
            self._mode_since_s = stamp_s
        self._last_mode = mode

    def next_step(self, status: VehicleStatus | None) -> EngageStep:
        """What to send now, given the latest status.

        Raises:
            EngageRefusedError: a heartbeat of this attempt broke the rule.
        """
        if self.refusal is not None:
            raise EngageRefusedError(self.refusal)
        if status is None or status.mode_name == INITIALISING or self.starting:
            return EngageStep.WAIT  # unknown, or starting: a mode set now would be undone
        if status.engaged:
            return EngageStep.DONE
        return EngageStep.ARM if status.guided else EngageStep.SET_GUIDED
