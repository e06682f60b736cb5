"""What ``neurotrack status`` makes of the daemon's telemetry, on a fake clock.

The daemon side is the real :class:`Telemetry`; its messages are packed as 1/191
sends them and parsed back, as the status command receives them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest
from neurotrack.service.cli.status import STALE_AFTER_S, DaemonStatus, LinkHealth, render
from neurotrack.service.mavlink.telemetry import StatusSnapshot, Telemetry
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

TRACKING = StatusSnapshot(
    state="tracking", cross_track_m=0.25, pos_error_m=0.5, rate_hz=49.5, missed_ticks=2,
    rejected_poses=3, waypoint_index=5, pose_age_s=0.02, progress=0.4, engaged=True,
    mode=15, armed=True, vehicle_age_s=0.3, x_m=12.5, y_m=-3.25, speed_mps=0.75,
    command_speed_mps=0.8,
)
IDLE = dataclasses.replace(TRACKING, state="idle", reason="vehicle disarmed", armed=False,
                           engaged=False, speed_mps=0.0, command_speed_mps=0.0)


class Wire:
    """The daemon's link as the status command hears it: packed at 1/191, parsed back."""

    def __init__(self, status: DaemonStatus) -> None:
        self.mav = mavlink2.MAVLink(self, 1, 191)
        self._parser = mavlink2.MAVLink(None)
        self.status = status
        self.now = 0.0
        self.drop_next = 0

    def write(self, buf: bytes) -> None:
        for msg in self._parser.parse_buffer(bytes(buf)) or []:
            if self.drop_next > 0:
                self.drop_next -= 1
                continue
            self.status.on_message(msg, self.now)

    def send(self, msg: Any) -> None:
        self.mav.send(msg)


def _setup() -> tuple[DaemonStatus, Wire, Telemetry]:
    status = DaemonStatus((1, 191))
    wire = Wire(status)
    return status, wire, Telemetry([wire], rate_hz=2.0)


def test_the_view_shows_mode_armed_position_speed_item_and_errors() -> None:
    status, _wire, telemetry = _setup()
    telemetry.publish(TRACKING, now=0.0)
    view = status.view(0.1)
    assert view["state"] == "tracking"
    assert (view["mode"], view["mode_number"], view["armed"], view["engaged"]) == (
        "GUIDED", 15, True, True)
    assert (view["x_m"], view["y_m"]) == (12.5, -3.25)
    assert view["speed_mps"] == pytest.approx(0.75)
    assert view["command_speed_mps"] == pytest.approx(0.8)
    assert view["current_item"] == 5
    assert view["progress"] == pytest.approx(0.4)
    assert (view["missed_ticks"], view["rejected_poses"]) == (2, 3)
    assert view["stale"] is False


def test_the_reason_comes_from_the_state_text_and_only_for_that_state() -> None:
    status, wire, telemetry = _setup()
    telemetry.publish(IDLE, now=0.0)
    assert status.view(0.0)["reason"] == "vehicle disarmed"
    wire.drop_next = 1  # the text announcing "tracking" is lost on the way
    telemetry.publish(TRACKING, now=0.5)
    view = status.view(0.5)
    assert (view["state"], view["reason"]) == ("tracking", None)  # not the old reason
    assert status.wants_state_text()


def test_a_lost_vehicle_is_stale_and_shows_no_item_progress_or_position() -> None:
    status, _wire, telemetry = _setup()
    telemetry.publish(TRACKING, now=0.0)
    lost = dataclasses.replace(TRACKING.without_vehicle(), state="idle", engaged=False,
                               reason="vehicle silent for more than 3 s", vehicle_age_s=3.1)
    telemetry.publish(lost, now=0.5)  # what is unknown is left out of the batches, and a
    telemetry.publish(lost, now=1.0)  # value missing from two batches is forgotten
    view = status.view(1.1)
    assert view["vehicle_stale"] is True
    assert (view["current_item"], view["progress"], view["x_m"], view["mode"]) == (
        None, None, None, None)
    text = render(view, (1, 191), "udpout:127.0.0.1:14560")
    assert "stale: not heard for 3.1 s" in text
    assert "40%" not in text
    assert "12.50" not in text


def test_a_silent_daemon_makes_the_whole_status_stale() -> None:
    status, _wire, telemetry = _setup()
    telemetry.publish(TRACKING, now=0.0)
    assert status.view(STALE_AFTER_S - 0.1)["stale"] is False
    view = status.view(STALE_AFTER_S + 0.5)
    assert view["stale"] is True
    assert all(view[key] is None for key in ("state", "current_item", "progress", "x_m"))
    assert "STALE, nothing heard for 3.5 s" in render(view, (1, 191), "udpout:h:1")


def test_a_value_the_daemon_stops_sending_is_forgotten_after_two_batches() -> None:
    status, wire, telemetry = _setup()
    telemetry.publish(TRACKING, now=0.0)
    for batch in range(1, 4):  # three batches without NT_X (a daemon that leaves it out)
        for name, value in (("NT_STATE", 1.0), ("NT_ENGAGED", 1.0)):
            wire.send(wire.mav.named_value_float_encode(batch * 500, name.encode(), value))
        if batch == 1:
            assert status.value("NT_X") == 12.5
    assert status.value("NT_X") is None


def test_mission_current_is_the_item_when_the_daemon_sends_it() -> None:
    status, wire, telemetry = _setup()
    telemetry.publish(TRACKING, now=0.0)
    wire.send(wire.mav.mission_current_encode(4, 6, 2, 0))
    assert status.view(0.1)[("current_item")] == 4
    assert status.view(0.1)["mission_items"] == 6


def test_messages_from_another_component_are_ignored() -> None:
    status = DaemonStatus((1, 192))
    _, wire, telemetry = _setup()
    wire.status = status
    telemetry.publish(TRACKING, now=0.0)
    assert status.link.received == 0
    assert status.state() is None


def test_link_health_counts_sequence_gaps_as_losses_and_wraps_at_256() -> None:
    health = LinkHealth()
    for seq in (250, 251, 253, 254, 255, 0, 3):  # 252 lost, then 1 and 2 across the wrap
        health.note(seq, now=1.0)
    assert (health.received, health.lost) == (7, 3)
    assert health.loss_fraction == pytest.approx(3 / 10)
    health.note(2, now=1.1)  # a late duplicate: not a loss of 255 messages
    assert health.lost == 3
