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
        "NT_ENGAGED": 1.0,
    })


def test_unknown_quantities_go_out_as_nan_not_as_a_stale_number() -> None:
    snapshot = dataclasses.replace(
        TRACKING, state="idle", cross_track_m=None, pos_error_m=None, waypoint_index=None,
        pose_age_s=None, progress=None, engaged=False,
    )
    values = dict(snapshot_values(snapshot))
    assert all(math.isnan(values[n]) for n in ("NT_XTRACK", "NT_POSERR", "NT_WP", "NT_PAGE"))
    assert math.isnan(values["NT_PROG"])
    assert (values["NT_STATE"], values["NT_ENGAGED"]) == (0.0, 0.0)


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
    stopping = dataclasses.replace(TRACKING, state="stopping", reason="stale pose")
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
