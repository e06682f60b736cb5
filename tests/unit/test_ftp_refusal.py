"""MAVLink FTP to 1/191 is refused at once, as MAVProxy needs to fall back to the list."""

from __future__ import annotations

import struct
from typing import Any

from neurotrack.service.mavlink.ftp import ERR_UNKNOWN_COMMAND, NAK_RATE_HZ, OP_NAK, FtpRefuser
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.recording_link import RecordingLink

OPEN_FILE_RO = 4


def _request(seq: int, opcode: int = OPEN_FILE_RO, target: int = 191) -> Any:
    header = struct.pack("<HBBBBBBI", seq, 7, opcode, 15, 0, 0, 0, 0) + b"@PARAM/param.pck"
    payload = list(header + bytes(251 - len(header)))
    msg = mavlink2.MAVLink_file_transfer_protocol_message(0, 1, target, payload)
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(mavlink2.MAVLink(None, 255, 190)))[0]


def test_an_open_request_gets_a_nak_for_that_request_addressed_to_its_sender() -> None:
    link, now = RecordingLink(), [0.0]
    FtpRefuser(clock=lambda: now[0]).handle(_request(41), link)
    (reply,) = link.messages
    assert (reply.target_system, reply.target_component) == (255, 190)
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, session, opcode, size, req_opcode) == (42, 7, OP_NAK, 1, OPEN_FILE_RO)
    assert bytes(reply.payload)[12] == ERR_UNKNOWN_COMMAND


def test_requests_for_other_components_and_replies_are_not_answered() -> None:
    link = RecordingLink()
    refuser = FtpRefuser()
    refuser.handle(_request(1, target=1), link)  # the autopilot's
    refuser.handle(_request(1, opcode=OP_NAK), link)  # not a request
    assert link.messages == []


def test_a_flood_of_requests_gets_no_more_naks_than_the_rate() -> None:
    link, now = RecordingLink(), [0.0]
    refuser = FtpRefuser(clock=lambda: now[0])
    for seq in range(500):
        refuser.handle(_request(seq), link)
    assert len(link.messages) == int(NAK_RATE_HZ)
