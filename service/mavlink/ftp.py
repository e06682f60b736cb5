"""MAVLink FTP on 1/191: refused at once, so a ground station falls back without waiting.

MAVProxy (and QGroundControl for some components) fetches parameters over MAVLink FTP
(``@PARAM/param.pck``) before the parameter protocol. A component that does not
answer makes it wait out the FTP timeout (measured: 11.7 s before MAVProxy 1.8.75
asked with PARAM_REQUEST_LIST). The daemon serves no files, so it answers every FTP
request addressed to it with the protocol's NAK, ``ERR_UnknownCommand``; MAVProxy
then gives up on FTP and asks for the list within a second
(``tests/sitl/test_mavproxy_interop.py``).
"""

from __future__ import annotations

import struct
from typing import Any, Protocol

__all__ = ["FtpRefuser"]

OP_NAK = 129
ERR_UNKNOWN_COMMAND = 7
_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset
PAYLOAD_LEN = 251


class FtpLink(Protocol):
    @property
    def mav(self) -> Any: ...

    def send(self, msg: Any) -> None: ...


class FtpRefuser:
    """NAKs every MAVLink FTP request addressed to (system_id, component_id)."""

    def __init__(self, system_id: int = 1, component_id: int = 191) -> None:
        self._ids = (system_id, component_id)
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
        if opcode >= OP_NAK - 1:  # an ACK or NAK, not a request
            return
        reply = _HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0)
        body = reply + bytes([ERR_UNKNOWN_COMMAND])
        body += bytes(PAYLOAD_LEN - len(body))
        link.send(link.mav.file_transfer_protocol_encode(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(body)))
        self.refused += 1
