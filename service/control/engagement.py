"""The engage and restart rules: when the operator has told the daemon it may drive.

A vehicle in GUIDED and armed accepts setpoints, but that alone never makes the
daemon drive: the operator's word must have been given *to this run of the
daemon*. So a daemon restarted under a vehicle that was left GUIDED and armed
does not move it, and neither does one that reloads a stored mission. The rules,
one per line (docs/DAEMON.md, "Engage and restart rules", says the same)::

    R1  motion only while the vehicle is engaged: GUIDED, armed, heard from
    R2  and while an engagement begun in this run is in force: the daemon saw the
        vehicle not engaged and then engaged (the operator selected GUIDED or armed,
        or auto_engage did after an upload), or a mission command arrived with
        auto_engage on (an upload, a set-current, a clear: the operator's word)
    R3  an engagement ends when the vehicle is seen not engaged or rebooted; it
        survives a silent link (a cable pulled, a radio fade): if the vehicle comes
        back still GUIDED and armed, driving resumes from rest
    R4  the mission stored when the daemon started follows ``mission.on_start``:
        hold     not driven until a mission command (upload, set-current) arrives
        resume   driven once engaged, from the nearest point of the leg it was on
        restart  driven once engaged, from its first item
    R5  auto_engage sets GUIDED and arms only after a mission command, or after an
        autopilot reboot that ended an engagement in force; never at start-up
    R6  a link without modes (CAN: "engaged" is the link being alive) is engaged by
        a mission command alone, since there is no mode to select

Pure logic: fed every vehicle status and mission event, it answers
:meth:`Engagement.refusal` (why an engaged-looking vehicle must not be driven,
None when it may) and says when auto_engage should act. The safety state machine
(:mod:`.safety`) asks it before it leaves IDLE. Whoever loads missions (the
daemon's own mission server, or an autopilot's mission followed by the daemon)
tells it which kind each is: :attr:`MissionOrigin.STORED` for the one found at
start-up, :attr:`MissionOrigin.COMMANDED` for every change after.
"""

from __future__ import annotations

import enum

from ..transports.base import VehicleStatus


class OnStart(enum.Enum):
    """What a restarted daemon does with the mission it finds (``mission.on_start``)."""

    HOLD = "hold"
    RESUME = "resume"
    RESTART = "restart"


class MissionOrigin(enum.Enum):
    """Where a mission came from, for the restart rule (R4)."""

    STORED = "stored"  # found at start-up (the daemon's store, or the autopilot's mission)
    COMMANDED = "commanded"  # uploaded, set-current or cleared while this run was up


ALREADY_ENGAGED = ("the vehicle was already GUIDED and armed when the daemon started: "
                   "select another mode and GUIDED again to engage")
NOT_ENGAGED_HERE = "not engaged since the daemon started: select GUIDED (and arm) to engage"
NO_MODES = "engaged by a mission command (upload or set current) after the daemon starts"
HELD = ("stored mission held after a restart (mission.on_start: hold): upload it again "
        "or set its current item to drive it")


class Engagement:
    """The rules of the module docstring, fed events, asked before every start of motion.

    Args:
        on_start: what to do with the mission found at start-up.
        auto_engage: the daemon may set GUIDED and arm (``link.auto_engage``).
        has_modes: the link has modes (MAVLink); False for CAN (R6).
    """

    def __init__(self, on_start: OnStart = OnStart.HOLD, auto_engage: bool = False,
                 has_modes: bool = True) -> None:
        self.on_start = on_start
        self.auto_engage = auto_engage
        self.has_modes = has_modes
        self.in_force = False  # an engagement begun in this run holds (R2, R3)
        self.held = False  # the stored mission waits for a mission command (R4, hold)
        self._was_engaged: bool | None = None  # the last status (None: none yet)
        self._engaged_at_start = False

    def on_vehicle(self, status: VehicleStatus, rebooted: bool = False) -> bool:
        """Take one vehicle status into account.

        Args:
            status: the vehicle's mode and armed state.
            rebooted: the autopilot rebooted since the previous status.

        Returns:
            True if auto_engage should engage the vehicle now (R5).
        """
        engaged = status.engaged
        was_in_force = self.in_force
        if rebooted or not engaged:
            self.in_force = False
        elif self._was_engaged is False:
            self.in_force = True  # seen not engaged, then engaged: the operator's doing
        if self._was_engaged is None and engaged:
            self._engaged_at_start = True
        if not engaged:
            self._engaged_at_start = False
        self._was_engaged = engaged
        return rebooted and was_in_force and self.auto_engage and not engaged

    def on_mission(self, origin: MissionOrigin, has_waypoints: bool) -> bool:
        """A mission was loaded (stored at start-up, or commanded since).

        Returns:
            True if auto_engage should engage the vehicle now (R5).
        """
        if origin is MissionOrigin.STORED:
            self.held = self.on_start is OnStart.HOLD
            return False
        self.held = False
        if self.auto_engage or not self.has_modes:
            # The mission command is the operator's word (R2, R6). If the vehicle turns
            # out not engaged, its next status ends this and auto_engage engages it.
            self.in_force = True
            return self.auto_engage and has_waypoints and self._was_engaged is not True
        return False

    def refusal(self) -> str | None:
        """Why an engaged vehicle must not be driven now (None: it may, R1 aside)."""
        if not self.in_force:
            if not self.has_modes:
                return NO_MODES
            return ALREADY_ENGAGED if self._engaged_at_start else NOT_ENGAGED_HERE
        if self.held:
            return HELD
        return None
