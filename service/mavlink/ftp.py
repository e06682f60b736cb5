"""MAVLink FTP on 1/191: refused at once, so a ground station falls back without waiting.

MAVProxy (and QGroundControl for some components) fetches parameters over MAVLink FTP
(``@PARAM/param.pck``) before the parameter protocol. A component that does not
answer makes it wait out the FTP timeout (measured: 11.7 s before MAVProxy 1.8.75
asked with PARAM_REQUEST_LIST). The daemon serves no files, so it answers every FTP
request addressed to it with the protocol's NAK, ``ERR_UnknownCommand``; MAVProxy
then gives up on FTP and asks for the list within a second
(``tests/sitl/test_mavproxy_interop.py``). At most :data:`NAK_RATE_HZ` NAKs go out a
second (a flood of requests costs no more); MAVProxy needs one.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from typing import Any, Protocol

from .params import TokenBucket

__all__ = ["FtpRefuser"]

OP_NAK = 129
ERR_UNKNOWN_COMMAND = 7
_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset
PAYLOAD_LEN = 251
NAK_RATE_HZ = 20.0


class FtpLink(Protocol):
    @property
    def mav(self) -> Any: ...

    def send(self, msg: Any) -> None: ...


class FtpRefuser:
    """NAKs every MAVLink FTP request addressed to (system_id, component_id)."""

    def __init__(self, system_id: int = 1, component_id: int = 191,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._ids = (system_id, component_id)
        self._naks = TokenBucket(NAK_RATE_HZ, NAK_RATE_HZ, clock)
        self.refused = 0

    def handle(self, msg: Any, link: FtpLink) -> None:
        """Answer an FTP request for us with a NAK; ignore anything else."""
        if msg.get_type() != "FILE_TRANSFER_PROTOCOL":
            return
        if (msg.target_system, msg.target_component) != self._ids:
            return
        payload = bytes(msg.payload)
        if len(payload) < _HEADER.size:
            return
        seq, session, opcode, *_ = _HEADER.unpack_from(payload)
        if opcode >= OP_NAK - 1 or not self._naks.take():  # an ACK or NAK; or a flood
            return
        reply = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0)
        body = reply + bytes([ERR_UNKNOWN_COMMAND])
        body += bytes(PAYLOAD_LEN - len(body))
        link.send(link.mav.file_transfer_protocol_encode(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(body)))
        self.refused += 1
