"""Telemetry: rate-limited NAMED_VALUE_FLOAT, immediate STATUSTEXT on state changes."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.service.mavlink.statustext import StatustextAssembler
from neurotrack.service.mavlink.telemetry import NAMES, StatusSnapshot, Telemetry, snapshot_values
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

TRACKING = StatusSnapshot(
    state="tracking", cross_track_m=0.25, pos_error_m=0.5, rate_hz=49.5, missed_ticks=2,
    rejected_poses=3, waypoint_index=4, pose_age_s=0.02, progress=0.4, engaged=True,
    mode=15, armed=True, vehicle_age_s=0.3, x_m=12.5, y_m=-3.25, speed_mps=0.75,
    command_speed_mps=0.8,
)


class RecordingLink:
    """A TelemetryLink that decodes what it is given, as a ground station would."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(self, 1, 191)
        self._parser = mavlink2.MAVLink(None)
        self.messages: list[Any] = []

    def write(self, buf: bytes) -> None:
        self.messages.extend(self._parser.parse_buffer(bytes(buf)) or [])

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def values(self) -> dict[str, float]:
        return {m.name: m.value for m in self.messages if m.get_type() == "NAMED_VALUE_FLOAT"}

    def texts(self) -> list[str]:
        assembler = StatustextAssembler()
        out = []
        for m in self.messages:
            if m.get_type() == "STATUSTEXT":
                text = assembler.add((1, 191), m.severity, m.text, m.id, m.chunk_seq, 0.0)
                if text is not None:
                    out.append(text.text)
        return out

    def count(self, kind: str) -> int:
        return sum(1 for m in self.messages if m.get_type() == kind)


def test_every_architecture_name_is_published_with_its_value() -> None:
    link = RecordingLink()
    Telemetry([link]).publish(TRACKING, now=0.0)
    assert set(link.values()) == set(NAMES)
    assert link.values() == pytest.approx({
        "NT_STATE": 1.0, "NT_XTRACK": 0.25, "NT_POSERR": 0.5, "NT_RATE": 49.5,
        "NT_MISSED": 2.0, "NT_REJECT": 3.0, "NT_WP": 4.0, "NT_PAGE": 0.02, "NT_PROG": 0.4,
        "NT_MODE": 15.0, "NT_ARMED": 1.0, "NT_VAGE": 0.3, "NT_X": 12.5, "NT_Y": -3.25,
        "NT_SPEED": 0.75, "NT_VCMD": 0.8, "NT_ENGAGED": 1.0,
    })


def test_engaged_is_the_last_value_of_every_batch() -> None:
    # `neurotrack status` counts an update when NT_ENGAGED (always sent) arrives.
    link = RecordingLink()
    Telemetry([link]).publish(TRACKING, now=0.0)
    names = [m.name for m in link.messages if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert names[-1] == "NT_ENGAGED"
    assert names == list(NAMES)


def test_a_lost_vehicle_leaves_nothing_known_only_from_it() -> None:
    values = dict(snapshot_values(TRACKING.without_vehicle()))
    for name in ("NT_XTRACK", "NT_POSERR", "NT_WP", "NT_PROG", "NT_MODE", "NT_ARMED",
                 "NT_X", "NT_Y", "NT_SPEED"):
        assert name not in values, name
    # what the daemon knows of itself stays: its loop, its counters, how long it has waited
    assert values["NT_RATE"] == pytest.approx(49.5)
    assert values["NT_VAGE"] == pytest.approx(0.3)
    assert values["NT_MISSED"] == 2.0


def _request(param1: float, target: tuple[int, int] = (1, 191)) -> Any:
    return mavlink2.MAVLink_command_long_message(
        *target, 512, 0, param1, 0, 0, 0, 0, 0, 0)


def _from_gcs(msg: Any) -> Any:
    """``msg`` as a daemon receives it from a ground station at 255/190."""
    sender = mavlink2.MAVLink(None, 255, 190)
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(sender))[0]


def test_a_request_for_statustext_repeats_the_state_and_its_reason_on_that_link_only() -> None:
    asker, other = RecordingLink(), RecordingLink()
    telemetry = Telemetry([asker, other])
    telemetry.publish(dataclasses.replace(TRACKING, state="idle", reason="vehicle disarmed"),
                      now=0.0)
    asker.messages.clear()
    other.messages.clear()
    telemetry.handle(_from_gcs(_request(253)), asker)
    acks = [m for m in asker.messages if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result, a.target_system, a.target_component) for a in acks] == [
        (512, 0, 255, 190)]
    assert asker.texts() == ["neurotrack: idle (vehicle disarmed)"]
    assert other.messages == []


def test_requests_for_other_messages_or_other_components_are_left_alone() -> None:
    link = RecordingLink()
    telemetry = Telemetry([link])
    telemetry.publish(TRACKING, now=0.0)
    link.messages.clear()
    telemetry.handle(_from_gcs(_request(0)), link)  # HEARTBEAT: not ours to answer
    telemetry.handle(_from_gcs(_request(253, target=(1, 1))), link)  # for the autopilot
    assert link.messages == []


def test_unknown_quantities_are_not_sent_never_nan_nor_a_stale_number() -> None:
    snapshot = dataclasses.replace(
        TRACKING, state="idle", cross_track_m=None, pos_error_m=None, waypoint_index=None,
        pose_age_s=None, progress=None, engaged=False, rate_hz=math.nan,
    )
    pairs = snapshot_values(snapshot)
    values = dict(pairs)
    for name in ("NT_XTRACK", "NT_POSERR", "NT_WP", "NT_PAGE", "NT_PROG", "NT_RATE"):
        assert name not in values, name
    assert all(math.isfinite(v) for _, v in pairs)
    assert (values["NT_STATE"], values["NT_ENGAGED"]) == (0.0, 0.0)
    assert pairs[-1][0] == "NT_ENGAGED"  # still ends the batch


def test_values_are_rate_limited_to_the_configured_rate() -> None:
    link = RecordingLink()
    telemetry = Telemetry([link], rate_hz=2.0)
    for tick in range(100):  # 2 s of a 50 Hz loop
        telemetry.publish(TRACKING, now=tick * 0.02)
    assert link.count("NAMED_VALUE_FLOAT") == 4 * len(NAMES)  # at t = 0, 0.5, 1.0, 1.5


def test_a_state_change_goes_out_at_once_as_statustext() -> None:
    link = RecordingLink()
    telemetry = Telemetry([link], rate_hz=2.0)
    telemetry.publish(TRACKING, now=0.0)
    telemetry.publish(TRACKING, now=0.01)
    stopping = dataclasses.replace(TRACKING, state="stopping", reason="stale pose", severity=4)
    telemetry.publish(stopping, now=0.02)  # inside the value period: only the text goes
    assert link.texts() == ["neurotrack: tracking", "neurotrack: stopping (stale pose)"]
    assert link.count("NAMED_VALUE_FLOAT") == len(NAMES)
    warnings = [m for m in link.messages if m.get_type() == "STATUSTEXT" and m.severity == 4]
    assert len(warnings) == 1


def test_a_long_state_text_is_chunked_and_reassembles() -> None:
    link = RecordingLink()
    reason = "pose older than 0.5 s from the autopilot (LOCAL_POSITION_NED stopped)"
    Telemetry([link]).publish(dataclasses.replace(TRACKING, reason=reason), now=0.0)
    assert link.count("STATUSTEXT") == 2
    assert link.texts() == [f"neurotrack: tracking ({reason})"]


def test_every_link_gets_the_same_telemetry() -> None:
    links = [RecordingLink(), RecordingLink()]
    Telemetry(links).publish(TRACKING, now=0.0)
    assert links[0].values() == links[1].values()
    assert links[0].texts() == links[1].texts() == ["neurotrack: tracking"]


def test_an_unknown_state_is_refused_and_nothing_is_sent() -> None:
    link = RecordingLink()
    with pytest.raises(ValueError, match="unknown state 'driving'"):
        Telemetry([link]).publish(dataclasses.replace(TRACKING, state="driving"), now=0.0)
    assert link.messages == []


@pytest.mark.parametrize("rate_hz", [0.0, -1.0, math.nan, math.inf])
def test_a_bad_rate_is_refused(rate_hz: float) -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        Telemetry([], rate_hz=rate_hz)


@settings(max_examples=150, deadline=None)
@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=400))
def test_any_text_sent_in_chunks_reassembles_exactly(text: str) -> None:
    link = RecordingLink()
    Telemetry([link]).send_text(text)
    assert link.texts() == [text]
