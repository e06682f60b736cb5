"""Daemon telemetry for a ground station: NAMED_VALUE_FLOAT values and STATUSTEXT.

The control loop hands :meth:`Telemetry.publish` a :class:`StatusSnapshot` every
tick; values go out on every link at most ``rate_hz`` times a second (names in
docs/ARCHITECTURE.md, decoded by ``neurotrack status``), and a change of state
(or of the reason for it) goes out at once as a STATUSTEXT, chunked per MAVLink 2
when longer than 50 characters, with the severity the safety layer gave the change
(``Severity``: ERROR for an abort or a failure, WARNING for a fault that stopped the
rover, NOTICE for a mission complete or cleared, INFO for normal progress). An
unknown quantity (no pose yet, no mission) is not sent in that batch: a
NAMED_VALUE_FLOAT has no "absent", NaN breaks a ground station's plots and
readouts, and a stale number would lie. NT_STATE and NT_ENGAGED are in every
batch, NT_ENGAGED last (so a reader knows a batch has ended and which values it
lacked). A daemon that has lost its vehicle (no status for
``safety.vehicle_timeout_s``) publishes none of what it knew about it: mode,
armed, position, speed, current item and progress are left out
(:meth:`StatusSnapshot.without_vehicle`).

    NT_STATE    0 idle, 1 tracking, 2 stopping, 3 holding, 4 waiting (for the autopilot)
    NT_XTRACK   cross-track error [m]          NT_POSERR  position error [m]
    NT_RATE     control loop rate [Hz]         NT_MISSED  missed ticks (count)
    NT_REJECT   rejected poses (count)         NT_WP      current mission item (seq)
    NT_PAGE     pose age [s]                   NT_PROG    mission progress 0..1
    NT_MODE     vehicle custom mode (HEARTBEAT.custom_mode; ArduPilot Rover numbers)
    NT_ARMED    1 armed, 0 disarmed            NT_VAGE    vehicle status age [s]
    NT_X        position x east [m]            NT_Y       position y north [m]
    NT_SPEED    ground speed [m/s]             NT_VCMD    commanded speed [m/s]
    NT_ENGAGED  1 if the vehicle is GUIDED and armed, else 0 (always the last of a batch)

The STATUSTEXT of the current state is announced on every change and, so that a
ground station started later can show why the daemon is idle or holding, sent
again on request: COMMAND_LONG MAV_CMD_REQUEST_MESSAGE (512) with param1 = 253
(STATUSTEXT) addressed to the daemon is answered with COMMAND_ACK and that text,
on the link it came from (:meth:`Telemetry.handle`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

STATE_CODES: dict[str, int] = {"idle": 0, "tracking": 1, "stopping": 2, "holding": 3,
                               "waiting": 4}
STATE_NAMES: dict[int, str] = {code: name for name, code in STATE_CODES.items()}

NAMES = (
    "NT_STATE", "NT_XTRACK", "NT_POSERR", "NT_RATE", "NT_MISSED", "NT_REJECT",
    "NT_WP", "NT_PAGE", "NT_PROG", "NT_MODE", "NT_ARMED", "NT_VAGE", "NT_X", "NT_Y",
    "NT_SPEED", "NT_VCMD", "NT_ENGAGED",
)

SEVERITY_WARNING = 4  # MAV_SEVERITY_WARNING
SEVERITY_NOTICE = 5  # MAV_SEVERITY_NOTICE
SEVERITY_INFO = 6  # MAV_SEVERITY_INFO
STATUSTEXT_CHUNK = 50
CMD_REQUEST_MESSAGE = 512  # MAV_CMD_REQUEST_MESSAGE
MSG_ID_STATUSTEXT = 253
RESULT_ACCEPTED = 0  # MAV_RESULT_ACCEPTED


@dataclass(frozen=True, slots=True)
class StatusSnapshot:
    """What the daemon is doing, as published.

    Attributes:
        state: "idle", "tracking", "stopping", "holding" or "waiting".
        cross_track_m: distance from the path [m], None without pose or path.
        pos_error_m: distance to the reference point [m], None without one.
        rate_hz: measured control loop rate [Hz].
        missed_ticks: control ticks missed so far (count).
        rejected_poses: poses the transport rejected so far (count).
        waypoint_index: seq of the mission item being approached (as ground stations
            count: an ArduPilot home item is 0), None without a mission.
        pose_age_s: age of the latest pose [s], None before the first.
        progress: mission progress 0..1 (1 = done), None without a mission.
        engaged: the vehicle is in GUIDED and armed.
        reason: why the daemon is in this state (e.g. "stale pose"), if any.
        mode: the vehicle's custom mode number (ArduPilot Rover: 15 GUIDED), None if
            unknown or the link has none (CAN).
        armed: the vehicle is armed, None if unknown.
        vehicle_age_s: time since the last vehicle status [s], None before the first.
        x_m: the rover's position, x east [m], None without a pose.
        y_m: the rover's position, y north [m], None without a pose.
        speed_mps: ground speed reported by the pose source [m/s], None if it has none.
        command_speed_mps: the speed command last sent [m/s].
        severity: MAV_SEVERITY of the STATUSTEXT announcing this state and reason.
    """

    state: str
    cross_track_m: float | None
    pos_error_m: float | None
    rate_hz: float
    missed_ticks: int
    rejected_poses: int
    waypoint_index: int | None
    pose_age_s: float | None
    progress: float | None
    engaged: bool
    reason: str | None = None
    mode: int | None = None
    armed: bool | None = None
    vehicle_age_s: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    speed_mps: float | None = None
    command_speed_mps: float | None = None
    severity: int = SEVERITY_INFO

    def without_vehicle(self) -> StatusSnapshot:
        """This snapshot with everything known only from the vehicle unknown.

        For a vehicle that is gone: its mode, armed state, position and speed, and
        the current item and progress measured along its path, would all be stale.
        """
        return dataclasses.replace(
            self, cross_track_m=None, pos_error_m=None, waypoint_index=None, progress=None,
            mode=None, armed=None, x_m=None, y_m=None, speed_mps=None)


class TelemetryLink(Protocol):
    """What telemetry needs from a link (a :class:`~.mavlink_link.MavlinkLink`)."""

    @property
    def mav(self) -> Any: ...

    def send(self, msg: Any) -> None: ...


def snapshot_values(snapshot: StatusSnapshot) -> list[tuple[str, float]]:
    """The (name, value) pairs published for a snapshot, in :data:`NAMES` order.

    A value that is unknown (None) is left out, and so is one that is not finite:
    NaN is never sent. NT_STATE and NT_ENGAGED are always there, NT_ENGAGED last.

    Raises:
        ValueError: the state is not one of :data:`STATE_CODES`.
    """
    if snapshot.state not in STATE_CODES:
        raise ValueError(
            f"telemetry: unknown state {snapshot.state!r}; valid: {', '.join(STATE_CODES)}"
        )
    armed = None if snapshot.armed is None else float(snapshot.armed)
    pairs: list[tuple[str, float | None]] = [
        ("NT_STATE", float(STATE_CODES[snapshot.state])),
        ("NT_XTRACK", snapshot.cross_track_m),
        ("NT_POSERR", snapshot.pos_error_m),
        ("NT_RATE", snapshot.rate_hz),
        ("NT_MISSED", float(snapshot.missed_ticks)),
        ("NT_REJECT", float(snapshot.rejected_poses)),
        ("NT_WP", None if snapshot.waypoint_index is None else float(snapshot.waypoint_index)),
        ("NT_PAGE", snapshot.pose_age_s),
        ("NT_PROG", snapshot.progress),
        ("NT_MODE", None if snapshot.mode is None else float(snapshot.mode)),
        ("NT_ARMED", armed),
        ("NT_VAGE", snapshot.vehicle_age_s),
        ("NT_X", snapshot.x_m),
        ("NT_Y", snapshot.y_m),
        ("NT_SPEED", snapshot.speed_mps),
        ("NT_VCMD", snapshot.command_speed_mps),
        ("NT_ENGAGED", 1.0 if snapshot.engaged else 0.0),
    ]
    return [(name, float(value)) for name, value in pairs
            if value is not None and math.isfinite(value)]


def state_text(snapshot: StatusSnapshot) -> str:
    """The STATUSTEXT announcing a snapshot's state: ``neurotrack: stopping (stale pose)``."""
    reason = f" ({snapshot.reason})" if snapshot.reason else ""
    return f"neurotrack: {snapshot.state}{reason}"


class Telemetry:
    """Publishes snapshots on every link.

    Args:
        links: the links to publish on (autopilot and GCS).
        rate_hz: NAMED_VALUE_FLOAT rate [Hz] (> 0).
    """

    def __init__(self, links: Sequence[TelemetryLink], rate_hz: float = 2.0) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"telemetry rate_hz must be a finite number > 0, got {rate_hz}")
        self.links = list(links)
        self.period_s = 1.0 / rate_hz
        self._next_values_s: float | None = None
        self._announced: tuple[str, str | None] | None = None
        self._state_text: tuple[str, int] | None = None  # (text, severity) last announced
        self._text_ids = itertools.cycle(range(1, 65536))
        self.values_sent = 0
        self.texts_sent = 0

    def publish(self, snapshot: StatusSnapshot, now: float) -> None:
        """Publish ``snapshot`` at clock time ``now`` [s] (values rate-limited).

        Raises:
            ValueError: the snapshot's state is unknown (nothing is sent then).
        """
        values = snapshot_values(snapshot)  # validates before anything goes out
        key = (snapshot.state, snapshot.reason)
        if key != self._announced:
            self._announced = key
            self._state_text = (state_text(snapshot), snapshot.severity)
            self.send_text(*self._state_text)
        if self._next_values_s is None or now >= self._next_values_s:
            self._next_values_s = now + self.period_s
            self._send_values(values, now)

    def send_text(self, text: str, severity: int = SEVERITY_INFO,
                  links: Sequence[TelemetryLink] | None = None) -> None:
        """Send a STATUSTEXT on every link (or on ``links``), in 50-character chunks."""
        data = text.encode("utf-8", errors="replace")
        if len(data) <= STATUSTEXT_CHUNK:
            chunks, text_id = [data], 0
        else:
            chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
            if len(chunks[-1]) == STATUSTEXT_CHUNK:
                chunks.append(b"")  # a short (empty) last chunk marks the end
            text_id = next(self._text_ids)
        for link in self.links if links is None else links:
            for seq, chunk in enumerate(chunks):
                link.send(link.mav.statustext_encode(severity, chunk, text_id, seq))
        self.texts_sent += 1

    def handle(self, msg: Any, link: TelemetryLink) -> None:
        """Answer a request for the current state text (see the module docstring).

        Anything else, or a request addressed to another component, is ignored.
        """
        if msg.get_type() != "COMMAND_LONG" or msg.command != CMD_REQUEST_MESSAGE:
            return
        if int(msg.param1) != MSG_ID_STATUSTEXT:
            return  # another message: not ours to refuse (a mission/param handler may answer)
        mav = link.mav
        if (msg.target_system, msg.target_component) != (mav.srcSystem, mav.srcComponent):
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        link.send(mav.command_ack_encode(CMD_REQUEST_MESSAGE, RESULT_ACCEPTED, 0, 0, *source))
        if self._state_text is not None:
            self.send_text(*self._state_text, links=[link])

    def _send_values(self, values: list[tuple[str, float]], now: float) -> None:
        boot_ms = int(now * 1000.0) & 0xFFFFFFFF
        for link in self.links:
            for name, value in values:
                link.send(link.mav.named_value_float_encode(boot_ms, name.encode(), value))
        self.values_sent += 1
