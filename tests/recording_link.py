"""A MAVLink link for unit tests that keeps every message sent on it, decoded.

It packs each message as the daemon's component (1/191) would and parses the bytes
back, as a ground station on the other end would see them.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class RecordingLink:
    """The ``send(msg)`` side of a link: each message packed from 1/191 and decoded again."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(self, 1, 191)
        self.messages: list[Any] = []

    def send(self, msg: Any) -> None:
        self.messages.append(mavlink2.MAVLink(None).parse_buffer(msg.pack(self.mav))[0])

    def values(self) -> dict[str, float]:
        """The last PARAM_VALUE of each parameter sent."""
        return {m.param_id: m.param_value for m in self.messages
                if m.get_type() == "PARAM_VALUE"}

    def texts(self) -> list[str]:
        """The STATUSTEXTs sent, in order."""
        return [m.text for m in self.messages if m.get_type() == "STATUSTEXT"]
