"""MAVLink endpoint URLs, parsed once into a :class:`LinkAddress`.

Spelled as pymavlink and MAVProxy spell them, so a config can be copied from a
``mavproxy.py --master=...`` line::

    udpin:HOST:PORT      listen for datagrams; reply to every peer heard from
    udpout:HOST:PORT     send datagrams to HOST:PORT (and read the replies)
    tcp:HOST:PORT        connect to a TCP server (reconnects while open)
    tcpin:HOST:PORT      listen for TCP clients
    /dev/ttyACM0,57600   a serial port and its baud rate (also serial:/dev/ttyACM0:57600)

``udp:`` is pymavlink's legacy spelling of ``udpin:``. A ``//`` after the scheme
(``udpin://0.0.0.0:14550``) is accepted too. Port 0 binds an ephemeral port.
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_BAUD = 115200  # pymavlink's default when a serial URL names no baud rate

_NET_SCHEMES = {
    "udpin": "udpin",
    "udp": "udpin",  # pymavlink's legacy spelling
    "udpout": "udpout",
    "tcp": "tcp",
    "tcpin": "tcpin",
}
_HELP = "use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or DEVICE[,BAUD]"


@dataclass(frozen=True, slots=True)
class LinkAddress:
    """A parsed MAVLink endpoint.

    Attributes:
        scheme: "udpin", "udpout", "tcp", "tcpin" or "serial".
        host: host name or address (network schemes; "" = all interfaces for *in).
        port: port number (network schemes; 0 = ephemeral for udpin/tcpin).
        device: serial device path (serial only).
        baud: serial baud rate [bit/s] (serial only).
    """

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def listens(self) -> bool:
        """True for the endpoints that wait for a peer (udpin, tcpin)."""
        return self.scheme in {"udpin", "tcpin"}


def parse_link_url(url: str) -> LinkAddress:
    """Parse a MAVLink endpoint URL.

    Raises:
        ValueError: naming the URL and what is wrong with it.
    """
    text = url.strip()
    if not text:
        raise ValueError(f"MAVLink URL {url!r} is empty; {_HELP}")
    scheme, sep, rest = text.partition(":")
    if sep and scheme.lower() in _NET_SCHEMES:
        return _parse_net(url, _NET_SCHEMES[scheme.lower()], rest.removeprefix("//"))
    if sep and scheme.lower() == "serial":
        return _parse_serial_colon(url, rest.removeprefix("//"))
    if text.startswith(("/", "COM", "com")):
        return _parse_serial_comma(url, text)
    raise ValueError(f"MAVLink URL {url!r}: unknown scheme {scheme!r}; {_HELP}")


def _parse_net(url: str, scheme: str, rest: str) -> LinkAddress:
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise ValueError(f"MAVLink URL {url!r}: expected {scheme}:HOST:PORT")
    port = _parse_int(url, "port", port_text, 0, 65535)
    if port == 0 and scheme in {"udpout", "tcp"}:
        raise ValueError(f"MAVLink URL {url!r}: {scheme} needs a destination port, not 0")
    if not host and scheme in {"udpout", "tcp"}:
        raise ValueError(f"MAVLink URL {url!r}: {scheme} needs a destination host")
    return LinkAddress(scheme, host=host.strip("[]"), port=port)


def _parse_serial_colon(url: str, rest: str) -> LinkAddress:
    device, sep, baud_text = rest.rpartition(":")
    if not sep or not baud_text.isdigit():  # no baud given: the whole rest is the device
        device, baud_text = rest, ""
    return _serial(url, device, baud_text)


def _parse_serial_comma(url: str, text: str) -> LinkAddress:
    device, _, baud_text = text.partition(",")
    return _serial(url, device, baud_text)


def _serial(url: str, device: str, baud_text: str) -> LinkAddress:
    if not device:
        raise ValueError(f"MAVLink URL {url!r}: no serial device")
    baud = _parse_int(url, "baud rate", baud_text, 50, 20_000_000) if baud_text else DEFAULT_BAUD
    return LinkAddress("serial", device=device, baud=baud)


def _parse_int(url: str, what: str, text: str, low: int, high: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"MAVLink URL {url!r}: {what} {text!r} is not a number") from None
    if not low <= value <= high:
        raise ValueError(f"MAVLink URL {url!r}: {what} {value} is outside {low}..{high}")
    return value
