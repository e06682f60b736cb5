"""When auto_engage may act, and when it must give up rather than fight the operator.

The rule (docs/MAVLINK.md, "Engagement"): auto_engage engages a *disarmed*
vehicle (select GUIDED, then arm), or completes arming one that is already in
GUIDED. It never changes the mode of an armed vehicle, and it never re-selects
GUIDED after the vehicle left it during the attempt: the transport cannot tell
the operator's mode switch from any other, and the safe reading is always that
someone took the vehicle over.

:class:`EngagementWatch` sees every HEARTBEAT of one attempt (not only the ones
the retry loop happens to wake for), so a GUIDED -> MANUAL -> ... sequence
between two retries is never missed. Pure logic: no I/O, no clock.
"""

from __future__ import annotations

import enum

from ..transports.base import TransportError, VehicleStatus


class EngageRefusedError(TransportError):
    """engage() gave up so as not to fight the operator; the message says why."""


class EngageStep(enum.Enum):
    """What an engagement attempt does next."""

    WAIT = "wait"  # no heartbeat yet: send nothing until the vehicle's state is known
    SET_GUIDED = "set_guided"
    ARM = "arm"
    DONE = "done"


class EngagementWatch:
    """Follows one engagement attempt, heartbeat by heartbeat.

    Call :meth:`observe` with every :class:`VehicleStatus` (the one in force when
    the attempt starts first), then :meth:`next_step` before sending anything.
    """

    __slots__ = ("refusal", "seen_guided")

    def __init__(self) -> None:
        self.seen_guided = False
        self.refusal: str | None = None

    def observe(self, status: VehicleStatus) -> None:
        """Take one heartbeat's status into account (the first refusal sticks)."""
        if self.refusal is not None:
            return
        if status.armed and not status.guided:
            self.refusal = (
                f"the vehicle is armed in {status.mode_name}: auto_engage never changes "
                "the mode of an armed vehicle"
            )
        elif self.seen_guided and not status.guided:
            self.refusal = (
                f"the vehicle left GUIDED for {status.mode_name} during engagement: "
                "auto_engage never re-selects GUIDED after the operator left it"
            )
        elif status.guided:
            self.seen_guided = True

    def next_step(self, status: VehicleStatus | None) -> EngageStep:
        """What to send now, given the latest status.

        Raises:
            EngageRefusedError: a heartbeat of this attempt broke the rule.
        """
        if self.refusal is not None:
            raise EngageRefusedError(self.refusal)
        if status is None:
            return EngageStep.WAIT
        if status.engaged:
            return EngageStep.DONE
        return EngageStep.ARM if status.guided else EngageStep.SET_GUIDED
