"""Daemon telemetry for a ground station: NAMED_VALUE_FLOAT values and STATUSTEXT.

The control loop hands :meth:`Telemetry.publish` a :class:`StatusSnapshot` every
tick; values go out on every link at most ``rate_hz`` times a second (names in
docs/ARCHITECTURE.md, decoded by ``neurotrack status``), and a change of state
(or of the reason for it) goes out at once as a STATUSTEXT, chunked per MAVLink 2
when longer than 50 characters. An unknown quantity (no pose yet, no mission) is
sent as NaN: a NAMED_VALUE_FLOAT has no "absent", and a stale number would lie.

    NT_STATE    0 idle, 1 tracking, 2 stopping, 3 holding
    NT_XTRACK   cross-track error [m]          NT_POSERR  position error [m]
    NT_RATE     control loop rate [Hz]         NT_MISSED  missed ticks (count)
    NT_REJECT   rejected poses (count)         NT_WP      current waypoint index
    NT_PAGE     pose age [s]                   NT_PROG    mission progress 0..1
    NT_ENGAGED  1 if the vehicle is GUIDED and armed, else 0
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

STATE_CODES: dict[str, int] = {"idle": 0, "tracking": 1, "stopping": 2, "holding": 3}
STATE_NAMES: dict[int, str] = {code: name for name, code in STATE_CODES.items()}

NAMES = (
    "NT_STATE", "NT_XTRACK", "NT_POSERR", "NT_RATE", "NT_MISSED", "NT_REJECT",
    "NT_WP", "NT_PAGE", "NT_PROG", "NT_ENGAGED",
)

SEVERITY_WARNING = 4  # MAV_SEVERITY_WARNING
SEVERITY_INFO = 6  # MAV_SEVERITY_INFO
STATUSTEXT_CHUNK = 50


@dataclass(frozen=True, slots=True)
class StatusSnapshot:
    """What the daemon is doing, as published.

    Attributes:
        state: "idle", "tracking", "stopping" or "holding".
        cross_track_m: distance from the path [m], None without pose or path.
        pos_error_m: distance to the reference point [m], None without one.
        rate_hz: measured control loop rate [Hz].
        missed_ticks: control ticks missed so far (count).
        rejected_poses: poses the transport rejected so far (count).
        waypoint_index: index of the waypoint being approached, None without a mission.
        pose_age_s: age of the latest pose [s], None before the first.
        progress: mission progress 0..1 (1 = done), None without a mission.
        engaged: the vehicle is in GUIDED and armed.
        reason: why the daemon is in this state (e.g. "stale pose"), if any.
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


class TelemetryLink(Protocol):
    """What telemetry needs from a link (a :class:`~.mavlink_link.MavlinkLink`)."""

    @property
    def mav(self) -> Any: ...

    def send(self, msg: Any) -> None: ...


def _opt(value: float | None) -> float:
    return math.nan if value is None else float(value)


def snapshot_values(snapshot: StatusSnapshot) -> list[tuple[str, float]]:
    """The (name, value) pairs published for a snapshot, in :data:`NAMES` order.

    Raises:
        ValueError: the state is not one of :data:`STATE_CODES`.
    """
    if snapshot.state not in STATE_CODES:
        raise ValueError(
            f"telemetry: unknown state {snapshot.state!r}; valid: {', '.join(STATE_CODES)}"
        )
    return [
        ("NT_STATE", float(STATE_CODES[snapshot.state])),
        ("NT_XTRACK", _opt(snapshot.cross_track_m)),
        ("NT_POSERR", _opt(snapshot.pos_error_m)),
        ("NT_RATE", float(snapshot.rate_hz)),
        ("NT_MISSED", float(snapshot.missed_ticks)),
        ("NT_REJECT", float(snapshot.rejected_poses)),
        ("NT_WP", _opt(snapshot.waypoint_index)),
        ("NT_PAGE", _opt(snapshot.pose_age_s)),
        ("NT_PROG", _opt(snapshot.progress)),
        ("NT_ENGAGED", 1.0 if snapshot.engaged else 0.0),
    ]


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
            severity = SEVERITY_WARNING if snapshot.state == "stopping" else SEVERITY_INFO
            self.send_text(state_text(snapshot), severity)
        if self._next_values_s is None or now >= self._next_values_s:
            self._next_values_s = now + self.period_s
            self._send_values(values, now)

    def send_text(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """Send a STATUSTEXT on every link, in 50-character chunks if needed."""
        data = text.encode("utf-8", errors="replace")
        if len(data) <= STATUSTEXT_CHUNK:
            chunks, text_id = [data], 0
        else:
            chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
            if len(chunks[-1]) == STATUSTEXT_CHUNK:
                chunks.append(b"")  # a short (empty) last chunk marks the end
            text_id = next(self._text_ids)
        for link in self.links:
            for seq, chunk in enumerate(chunks):
                link.send(link.mav.statustext_encode(severity, chunk, text_id, seq))
        self.texts_sent += 1

    def _send_values(self, values: list[tuple[str, float]], now: float) -> None:
        boot_ms = int(now * 1000.0) & 0xFFFFFFFF
        for link in self.links:
            for name, value in values:
                link.send(link.mav.named_value_float_encode(boot_ms, name.encode(), value))
        self.values_sent += 1
