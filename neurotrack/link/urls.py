"""Link URLs: the one grammar every command and config key uses, parsed once.

The spellings are pymavlink's (and so MAVProxy's), so a link can be copied from a
``mavproxy.py --master=...`` line; the whole table, with the mistakes that are
refused and what each message says, is docs/LINKS.md::

    udpin:HOST:PORT        MAVLink over UDP, listen on HOST:PORT (port 0: any free port)
    udpout:HOST:PORT       MAVLink over UDP, send to HOST:PORT
    tcp:HOST:PORT          MAVLink over TCP, connect to HOST:PORT
    tcpin:HOST:PORT        MAVLink over TCP, accept a client on HOST:PORT (port 0: any)
    udp:HOST:PORT          pymavlink's legacy spelling of udpin:
    DEVICE[,BAUD]          MAVLink over a serial port under /dev/ (default 115200 baud)
    serial:DEVICE[:BAUD]   the same, spelled as a URL
    can:INTERFACE:CHANNEL  CAN through python-can (can:socketcan:can0, can:virtual:ch0)
    memory:NAME            the in-process test backend

An optional ``//`` after a scheme is accepted (``udpin://127.0.0.1:14550``). Only
ASCII is accepted (``udpin:127.0.0.1:１２３`` is refused: fullwidth digits are not
a port). HOST is a host name or an IPv4 address: pymavlink, which the simulator
and the upload tool open links with, cannot open IPv6 addresses.

:func:`parse_link_url` returns a :class:`LinkUrl` or raises :class:`LinkUrlError`,
whose ``problem`` says what is wrong in words that need no URL around them (the
daemon's config reports it under the key), and whose message adds the URL.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Collection
from dataclasses import dataclass

DEFAULT_BAUD = 115200  # a serial link that names no baud rate (docs/MAVLINK.md promises it)
MIN_BAUD, MAX_BAUD = 50, 20_000_000
KINDS = ("mavlink", "can", "memory")
NETWORK_SCHEMES = ("udpin", "udpout", "tcp", "tcpin")
LISTENING_SCHEMES = ("udpin", "tcpin")  # port 0 = an ephemeral port
_LEGACY = {"udp": "udpin"}
_SPELLINGS = ("udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
              "/dev/DEVICE[,BAUD], serial:/dev/DEVICE[:BAUD], can:INTERFACE:CHANNEL "
              "or memory:NAME")
_HOST_NAME = re.compile(r"[A-Za-z0-9_]([A-Za-z0-9_.-]*[A-Za-z0-9_])?")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
_DIGITS = re.compile(r"[0-9]+")
_DOTTED_DIGITS = re.compile(r"[0-9.]+")
_BY_PATH = "/dev/serial/by-path/"  # udev's names with ':' in them
_KIND_NAMES = {"mavlink": "a MAVLink URL (udpin:, udpout:, tcp:, tcpin:, a serial device)",
               "can": "a CAN URL (can:INTERFACE:CHANNEL)", "memory": "memory:NAME"}


class LinkUrlError(ValueError):
    """A link URL that cannot be used.

    Attributes:
        url: the URL as given.
        problem: what is wrong, without the URL (e.g. for a config key's report).
    """

    def __init__(self, url: str, problem: str) -> None:
        super().__init__(f"link URL {url!r}: {problem}")
        self.url = url
        self.problem = problem


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed link URL.

    Attributes:
        kind: the backend: "mavlink", "can" or "memory".
        scheme: udpin/udpout/tcp/tcpin/serial for MAVLink, else "can" or "memory".
        host: the host (MAVLink udp/tcp), else "".
        port: the port (MAVLink udp/tcp; 0 = ephemeral, listening schemes only), else 0.
        device: the serial device path (MAVLink serial), else "".
        baud: the serial baud rate [bit/s] (MAVLink serial), else 0.
        interface: the python-can interface (CAN), else "".
        channel: the python-can channel (CAN) or the memory channel name, else "".
    """

    kind: str
    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    interface: str = ""
    channel: str = ""

    @property
    def pymavlink(self) -> str:
        """The URL as pymavlink's ``mavlink_connection`` takes it ("" if not MAVLink)."""
        if self.scheme in NETWORK_SCHEMES:
            return f"{self.scheme}:{self.host}:{self.port}"
        if self.scheme == "serial":
            return f"{self.device},{self.baud}"
        return ""

    @property
    def listens(self) -> bool:
        """True for the endpoints that wait for a peer (udpin, tcpin)."""
        return self.scheme in LISTENING_SCHEMES

    @property
    def is_loopback(self) -> bool:
        """True if this link cannot leave the machine (what ``--speedup`` requires).

        No name is resolved: only ``localhost``, a 127.x address, a memory channel and
        python-can's ``virtual`` bus count.
        """
        if self.kind == "memory":
            return True
        if self.kind == "can":
            return self.interface == "virtual"
        if self.scheme == "serial":
            return False
        if self.host == "localhost":
            return True
        try:
            return ipaddress.IPv4Address(self.host).is_loopback
        except ValueError:
            return False

    def __str__(self) -> str:
        """The canonical spelling (pymavlink's for MAVLink)."""
        if self.kind == "mavlink":
            return self.pymavlink
        if self.kind == "can":
            return f"can:{self.interface}:{self.channel}"
        return f"memory:{self.channel}"


def parse_link_url(url: str, kinds: Collection[str] = KINDS) -> LinkUrl:
    """Parse a link URL (the grammar is in the module docstring and docs/LINKS.md).

    Args:
        url: the URL as written (surrounding whitespace is ignored).
        kinds: the backends this use accepts, e.g. ``("mavlink",)`` for ``--to``.

    Raises:
        LinkUrlError: the URL is malformed, or of a kind not in ``kinds``; the
            message names the mistake and shows the right spelling where there is one.
    """
    parsed = _parse(url, url.strip())
    if parsed.kind not in kinds:
        wanted = " or ".join(_KIND_NAMES[k] for k in kinds)
        raise LinkUrlError(url, f"must be {wanted}, got a {parsed.kind} URL")
    return parsed


def _parse(url: str, text: str) -> LinkUrl:
    if not text:
        raise LinkUrlError(url, f"is empty; use {_SPELLINGS}")
    _check_ascii(url, text)
    if text.startswith("/"):
        return _parse_serial_comma(url, text)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise LinkUrlError(url, f"has no scheme; use {_SPELLINGS}")
    scheme = _LEGACY.get(scheme.lower(), scheme.lower())
    rest = rest.removeprefix("//")
    if scheme in NETWORK_SCHEMES:
        return _parse_network(url, scheme, rest)
    if scheme == "serial":
        return _parse_serial_colon(url, rest)
    if scheme == "can":
        return _parse_can(url, rest)
    if scheme == "memory":
        return _parse_memory(url, rest)
    raise LinkUrlError(url, _unknown_scheme(text, scheme))


def _check_ascii(url: str, text: str) -> None:
    for index, char in enumerate(text):
        if not (char.isascii() and char.isprintable()) or char.isspace():
            raise LinkUrlError(url, (
                f"character {char!r} (U+{ord(char):04X}) at position {index} is not allowed: "
                "a link URL is printable ASCII without spaces (ports and baud rates are "
                "the digits 0-9)"))


def _unknown_scheme(text: str, scheme: str) -> str:
    host, _, port = text.rpartition(":")
    if _DIGITS.fullmatch(port) and host and ":" not in host and _looks_like_host(host):
        return (f"has no scheme; did you mean udpout:{text} (send to that address) or "
                f"udpin:{text} (listen on it)?")
    known = ", ".join((*NETWORK_SCHEMES, "udp", "serial", "can", "memory"))
    return f"unknown scheme {scheme!r} (known: {known}); use {_SPELLINGS}"


def _looks_like_host(host: str) -> bool:
    if host == "localhost" or _is_ipv4(host):
        return True
    return "." in host and _is_host_name(host)


def _is_host_name(host: str) -> bool:
    # All digits and dots is an IPv4 address or nothing ("999.1.1.1" is no name).
    return bool(_HOST_NAME.fullmatch(host)) and not _DOTTED_DIGITS.fullmatch(host)


def _is_ipv4(host: str) -> bool:
    try:
        ipaddress.IPv4Address(host)
    except ValueError:
        return False
    return True


def _number(url: str, what: str, text: str, low: int, high: int) -> int:
    if not _DIGITS.fullmatch(text):
        shown = f"{text!r}" if text else "nothing"
        raise LinkUrlError(url, f"{what} must be a number {low}..{high}, got {shown}")
    value = int(text)
    if not low <= value <= high:
        raise LinkUrlError(url, f"{what} must be a number {low}..{high}, got {value}")
    return value


def _parse_network(url: str, scheme: str, rest: str) -> LinkUrl:
    if rest.startswith("["):
        raise LinkUrlError(url, "IPv6 addresses are not supported (pymavlink cannot open "
                                "them); use an IPv4 address or a host name")
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise LinkUrlError(url, f"expected {scheme}:HOST:PORT")
    if ":" in host:
        raise LinkUrlError(url, f"expected {scheme}:HOST:PORT with one ':' before the port "
                                "(IPv6 addresses are not supported)")
    _check_host(url, scheme, host)
    low = 0 if scheme in LISTENING_SCHEMES else 1
    if _DIGITS.fullmatch(port_text) and int(port_text) == 0 and low == 1:
        raise LinkUrlError(url, (
            f"{scheme} needs a destination port 1..65535; port 0 (any free port) is "
            "only for the listening udpin: and tcpin:"))
    port = _number(url, "port", port_text, low, 65535)
    return LinkUrl("mavlink", scheme, host=host, port=port)


def _check_host(url: str, scheme: str, host: str) -> None:
    if not host:
        where = ("0.0.0.0 for every interface, 127.0.0.1 for this machine only"
                 if scheme in LISTENING_SCHEMES else "the address to reach")
        raise LinkUrlError(url, f"{scheme} needs a host before the port ({where})")
    if not (_is_ipv4(host) or _is_host_name(host)):
        raise LinkUrlError(url, f"host {host!r} is neither an IPv4 address nor a host name")


def _parse_serial_comma(url: str, text: str) -> LinkUrl:
    device, comma, baud_text = text.partition(",")
    if not comma:
        head, colon, tail = text.rpartition(":")
        if colon and _DIGITS.fullmatch(tail) and int(tail) >= MIN_BAUD:
            raise LinkUrlError(url, (
                f"the baud rate goes after a comma: {head},{tail} "
                f"(or serial:{head}:{tail})"))
    _check_device(url, device)
    baud = _number(url, "baud rate", baud_text, MIN_BAUD, MAX_BAUD) if comma else DEFAULT_BAUD
    return LinkUrl("mavlink", "serial", device=device, baud=baud)


def _parse_serial_colon(url: str, rest: str) -> LinkUrl:
    if "," in rest:
        device, _, baud_text = rest.partition(",")
        raise LinkUrlError(url, (
            f"a serial: URL takes the baud rate after a colon: serial:{device}:{baud_text} "
            f"(or {device},{baud_text})"))
    device, colon, baud_text = rest.rpartition(":")
    if not colon or (rest.startswith(_BY_PATH) and not _DIGITS.fullmatch(baud_text)):
        device, colon = rest, ""  # no baud: the whole rest is the device
    _check_device(url, device)
    baud = _number(url, "baud rate", baud_text, MIN_BAUD, MAX_BAUD) if colon else DEFAULT_BAUD
    return LinkUrl("mavlink", "serial", device=device, baud=baud)


def _check_device(url: str, device: str) -> None:
    if not device.startswith("/dev/") or device.rstrip("/") == "/dev":
        shown = repr(device) if device else "no device"
        raise LinkUrlError(url, (
            f"serial devices live under /dev/ (e.g. /dev/ttyACM0, /dev/serial0, "
            f"/dev/serial/by-id/...), got {shown}"))
    if ":" in device and not device.startswith(_BY_PATH):
        raise LinkUrlError(url, (
            f"device {device!r} has a ':' (only /dev/serial/by-path/ names do); the baud "
            f"rate goes after a comma: {device.partition(':')[0]},BAUD"))


def _parse_can(url: str, rest: str) -> LinkUrl:
    interface, sep, channel = rest.partition(":")
    if not sep or not interface or not channel:
        raise LinkUrlError(url, "expected can:INTERFACE:CHANNEL (e.g. can:socketcan:can0)")
    if not _NAME.fullmatch(interface):
        raise LinkUrlError(url, f"CAN interface {interface!r} is not a python-can interface name")
    return LinkUrl("can", "can", interface=interface, channel=channel)


def _parse_memory(url: str, rest: str) -> LinkUrl:
    if not _NAME.fullmatch(rest):
        raise LinkUrlError(url, "expected memory:NAME (letters, digits, '_', '.', '-')")
    return LinkUrl("memory", "memory", channel=rest)
