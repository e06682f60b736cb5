"""The one link-URL grammar (neurotrack.link.urls), and every URL the docs show."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neurotrack.link.urls import DEFAULT_BAUD, LinkUrl, LinkUrlError, parse_link_url

ROOT = Path(__file__).resolve().parents[2]

# The seven sample URLs on which the three old parsers disagreed (issue 11), and more.
PARSED = [
    ("udpin:0.0.0.0:14550", LinkUrl("mavlink", "udpin", host="0.0.0.0", port=14550)),
    ("udpin://127.0.0.1:14550", LinkUrl("mavlink", "udpin", host="127.0.0.1", port=14550)),
    ("udpin:127.0.0.1:0", LinkUrl("mavlink", "udpin", host="127.0.0.1", port=0)),
    ("udp:127.0.0.1:14550", LinkUrl("mavlink", "udpin", host="127.0.0.1", port=14550)),
    ("UDPOUT:localhost:14560", LinkUrl("mavlink", "udpout", host="localhost", port=14560)),
    ("tcp:127.0.0.1:5760", LinkUrl("mavlink", "tcp", host="127.0.0.1", port=5760)),
    ("tcpin:0.0.0.0:0", LinkUrl("mavlink", "tcpin", host="0.0.0.0", port=0)),
    ("/dev/ttyACM0,57600", LinkUrl("mavlink", "serial", device="/dev/ttyACM0", baud=57600)),
    ("/dev/ttyUSB0", LinkUrl("mavlink", "serial", device="/dev/ttyUSB0", baud=115200)),
    ("serial:/dev/ttyAMA0:921600", LinkUrl("mavlink", "serial", device="/dev/ttyAMA0",
                                           baud=921600)),
    ("serial:/dev/ttyACM0", LinkUrl("mavlink", "serial", device="/dev/ttyACM0", baud=115200)),
    ("serial:///dev/ttyACM0:57600", LinkUrl("mavlink", "serial", device="/dev/ttyACM0",
                                            baud=57600)),
    ("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0-port0", LinkUrl(
        "mavlink", "serial", device="/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0-port0",
        baud=115200)),
    ("can:socketcan:can0", LinkUrl("can", "can", interface="socketcan", channel="can0")),
    ("can:udp_multicast:239.0.0.1", LinkUrl("can", "can", interface="udp_multicast",
                                            channel="239.0.0.1")),
    ("memory:bench", LinkUrl("memory", "memory", channel="bench")),
    ("  udpin:127.0.0.1:14550\n", LinkUrl("mavlink", "udpin", host="127.0.0.1", port=14550)),
]


@pytest.mark.parametrize(("url", "expected"), PARSED, ids=[u.strip() for u, _ in PARSED])
def test_a_url_is_parsed_once_into_its_parts(url: str, expected: LinkUrl) -> None:
    assert parse_link_url(url) == expected


@pytest.mark.parametrize(("url", "pymavlink"), [
    ("udpin://127.0.0.1:14550", "udpin:127.0.0.1:14550"),
    ("udp:0.0.0.0:14550", "udpin:0.0.0.0:14550"),
    ("/dev/ttyUSB0", "/dev/ttyUSB0,115200"),
    ("serial:/dev/ttyAMA0:921600", "/dev/ttyAMA0,921600"),
    ("can:socketcan:can0", ""),
])
def test_the_pymavlink_spelling_is_what_mavlink_connection_takes(url: str, pymavlink: str) -> None:
    assert parse_link_url(url).pymavlink == pymavlink


def test_one_default_baud_everywhere_is_115200() -> None:
    assert DEFAULT_BAUD == 115200
    assert parse_link_url("/dev/ttyUSB0").baud == parse_link_url("serial:/dev/ttyUSB0").baud


@pytest.mark.parametrize(("url", "loopback"), [
    ("udpin://127.0.0.1:14550", True),  # the old registry took "//127.0.0.1" for the host
    ("udpout:localhost:14550", True),
    ("udpin:127.0.0.2:14550", True),
    ("udpin:0.0.0.0:14550", False),
    ("udpout:10.0.0.2:14550", False),
    ("udpout:myhost.local:14550", False),  # never resolved
    ("/dev/ttyUSB0", False),
    ("can:virtual:ch0", True),
    ("can:udp_multicast:239.0.0.1", False),  # the daemon adds its netns rule on top
    ("memory:x", True),
])
def test_loopback_is_decided_from_the_url_alone(url: str, loopback: bool) -> None:
    assert parse_link_url(url).is_loopback is loopback


def test_a_use_that_needs_mavlink_refuses_another_kind_naming_the_kind() -> None:
    with pytest.raises(LinkUrlError, match=r"must be a MAVLink URL .* got a can URL"):
        parse_link_url("can:socketcan:can0", kinds=("mavlink",))


@pytest.mark.parametrize(("url", "complaint"), [
    ("", "is empty"),
    ("udpin:14550", "expected udpin:HOST:PORT"),
    ("udpout:127.0.0.1:port", "port must be a number 1..65535, got 'port'"),
    ("tcp:127.0.0.1:70000", "port must be a number 1..65535, got 70000"),
    ("udpin:127.0.0.1:70000", "port must be a number 0..65535, got 70000"),
    ("tcp:127.0.0.1:0", "tcp needs a destination port"),
    ("udpout:127.0.0.1:00", "udpout needs a destination port"),
    ("udpout::14550", "udpout needs a host before the port (the address to reach)"),
    ("udpin:999.1.1.1:5", "host '999.1.1.1' is neither an IPv4 address nor a host name"),
    ("udpin:::1:14550", "IPv6 addresses are not supported"),
    ("udpin:[::1]:14550", "IPv6 addresses are not supported"),
    ("/dev/ttyUSB0,", "baud rate must be a number 50..20000000, got nothing"),
    ("/dev/ttyUSB0,0", "got 0"),
    ("/dev/", "serial devices live under /dev/"),
    ("serial:/dev/ttyACM0:fast", "baud rate must be a number 50..20000000, got 'fast'"),
    ("serial:/dev/ttyACM0:", "got nothing"),
    ("/dev/ttyUSB0:1", "has a ':' (only /dev/serial/by-path/ names do)"),
    ("ttyUSB0", "has no scheme; use udpin:HOST:PORT"),
    ("localhost:14550", "did you mean udpout:localhost:14550"),
    ("udpin:127.0.0.1:14550 #", "character ' ' (U+0020) at position 21"),
    ("udpin:127.0.0.1:1\u00b2", "U+00B2"),  # superscript two: str.isdigit() says yes
    ("memory:", "expected memory:NAME"),
    ("can:socketcan:", "expected can:INTERFACE:CHANNEL"),
])
def test_a_bad_url_is_refused_naming_the_url_and_the_mistake(url: str, complaint: str) -> None:
    with pytest.raises(LinkUrlError, match=re.escape(complaint)) as info:
        parse_link_url(url)
    assert str(info.value).startswith(f"link URL {url!r}: ")
    assert info.value.problem in str(info.value)


@settings(max_examples=400, deadline=None)
@given(st.text(max_size=40))
def test_any_string_either_parses_or_is_refused_with_a_link_url_error(url: str) -> None:
    error: LinkUrlError | None = None
    try:
        parsed = parse_link_url(url)
    except LinkUrlError as exc:
        error = exc
    if error is not None:
        assert error.url == url
        return
    assert parsed.kind in {"mavlink", "can", "memory"}
    assert parse_link_url(str(parsed)) == parsed  # the canonical spelling parses back


# ------------------------------------------------------ every URL the documentation shows

DOC_FILES = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
                    *(p for p in (ROOT / "deploy").iterdir() if p.is_file())])
_CANDIDATE = re.compile(r"^(?:(?:udpin|udpout|udp|tcpin|tcp|serial|can|memory):.+|/dev/.+)$",
                        re.IGNORECASE)
_SPLIT = re.compile(r"[\s`|'\"()<>=]+")
_PLACEHOLDER_FIELD = re.compile(r"^[A-Z][A-Z_-]*$")  # HOST, PORT, ROVER-ADDRESS, H, ...


def _is_placeholder(token: str) -> bool:
    fields = re.split(r"[:,/\[\]]", token)
    return "..." in token or any(_PLACEHOLDER_FIELD.match(f) for f in fields if f)


def _doc_urls() -> list[tuple[str, str]]:
    found: list[tuple[str, str]] = []
    for path in DOC_FILES:
        text = path.read_text(encoding="utf-8", errors="replace")
        for raw in _SPLIT.split(text):
            token = raw.rstrip(".,;:")
            if _CANDIDATE.match(token) and not _is_placeholder(raw):
                found.append((str(path.relative_to(ROOT)), token))
    return sorted(set(found))


def _refused_table() -> dict[str, str]:
    text = (ROOT / "docs" / "LINKS.md").read_text(encoding="utf-8")
    section = text.split("## Refused", 1)[1]
    rows = re.findall(r"^\| `([^`]*)` \| `([^`]*)` \|$", section, re.MULTILINE)
    return dict(rows)


REFUSED = _refused_table()


def test_the_docs_show_the_urls_this_test_runs() -> None:
    urls = {url for _, url in _doc_urls()}
    assert {"udpin:127.0.0.1:14550", "/dev/ttyACM0,57600", "can:socketcan:can0",
            "serial:/dev/ttyAMA0:921600", "udpin://127.0.0.1:14550"} <= urls
    assert len(REFUSED) >= 10
    assert "/dev/ttyAMA0:921600" in REFUSED
    assert "127.0.0.1:14560" in REFUSED


@pytest.mark.parametrize(("where", "url"), _doc_urls(), ids=lambda v: v)
def test_every_url_in_the_docs_parses_or_is_a_documented_refusal(where: str, url: str) -> None:
    if url in REFUSED:
        with pytest.raises(LinkUrlError, match=re.escape(REFUSED[url])):
            parse_link_url(url)
    else:
        parse_link_url(url)  # a LinkUrlError here names the doc (see the test id)


@pytest.mark.parametrize(("url", "message"), sorted(REFUSED.items()), ids=lambda v: v)
def test_every_documented_refusal_fails_with_the_documented_message(url: str,
                                                                    message: str) -> None:
    with pytest.raises(LinkUrlError, match=re.escape(message)):
        parse_link_url(url)
