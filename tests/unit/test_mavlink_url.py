"""MAVLink link URLs, parsed as pymavlink spells them (no socket is opened here)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.url import LinkAddress, parse_link_url


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("udpin:0.0.0.0:14550", LinkAddress("udpin", "0.0.0.0", 14550)),
        ("udpin://127.0.0.1:0", LinkAddress("udpin", "127.0.0.1", 0)),
        ("udp:127.0.0.1:14550", LinkAddress("udpin", "127.0.0.1", 14550)),
        ("udpout:localhost:14560", LinkAddress("udpout", "localhost", 14560)),
        ("tcp:127.0.0.1:5760", LinkAddress("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5760", LinkAddress("tcpin", "0.0.0.0", 5760)),
        ("/dev/ttyACM0,57600", LinkAddress("serial", device="/dev/ttyACM0", baud=57600)),
        ("/dev/ttyUSB1", LinkAddress("serial", device="/dev/ttyUSB1", baud=115200)),
        ("serial:/dev/ttyACM0:921600", LinkAddress("serial", device="/dev/ttyACM0", baud=921600)),
        ("serial:/dev/serial/by-id/usb-ArduPilot", LinkAddress(
            "serial", device="/dev/serial/by-id/usb-ArduPilot", baud=115200)),
    ],
)
def test_urls_are_parsed_as_pymavlink_spells_them(url: str, expected: LinkAddress) -> None:
    assert parse_link_url(url) == expected


@pytest.mark.parametrize(
    ("url", "complaint"),
    [
        ("", "empty"),
        ("udp-in:1.2.3.4:5", "unknown scheme 'udp-in'"),
        ("udpin:14550", "expected udpin:HOST:PORT"),
        ("udpout:127.0.0.1:port", "port 'port' is not a number"),
        ("tcp:127.0.0.1:70000", "port 70000 is outside 0..65535"),
        ("udpout:127.0.0.1:0", "needs a destination port"),
        ("/dev/ttyACM0,fast", "baud rate 'fast' is not a number"),
        ("serial::57600", "no serial device"),
    ],
)
def test_bad_urls_are_refused_naming_the_url_and_the_problem(url: str, complaint: str) -> None:
    with pytest.raises(ValueError, match=complaint) as info:
        parse_link_url(url)
    assert repr(url) in str(info.value)


def test_a_signing_key_of_the_wrong_length_is_refused() -> None:
    with pytest.raises(ValueError, match="32 bytes, got 16"):
        MavlinkLink("udpin:127.0.0.1:0", name="x", signing_key=b"k" * 16)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_any_string_either_parses_or_is_refused_with_a_value_error(url: str) -> None:
    message: str | None = None
    try:
        address = parse_link_url(url)
    except ValueError as exc:
        message = str(exc)
    if message is not None:
        assert repr(url) in message
    else:
        assert address.scheme in {"udpin", "udpout", "tcp", "tcpin", "serial"}
