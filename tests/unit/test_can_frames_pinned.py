"""The CAN wire format pinned to fixed bytes, not only to round trips through our own code.

Every expected frame below is written out by hand from neurotrack/data/rover.dbc
(Intel byte order, ``@1``: bit 0 is the least significant bit of byte 0; signed
signals are two's complement), and every expected CRC is the CRC-8 SAE J1850 of the
frame id (2 bytes, little-endian) followed by payload bytes 0-6. The CRC values were
computed with crccheck's independent ``Crc8SaeJ1850`` and are written here as
literals; the algorithm itself is pinned to the published check value and to the
AUTOSAR CRC library's test vectors.

    POSE_XY    0x110  | x_m 24 bit 1 mm | y_m 24 bit 1 mm | counter:4 pad:4 | crc |
    POSE_THETA 0x111  | theta_rad 16 bit 1e-4 | v_mps 16 bit 1 mm/s | w_rad_s 16 bit
                      1e-3 rad/s | counter:4 pad:4 | crc |
    VEL_CMD    0x120  | v_mps 16 bit | w_rad_s 16 bit | enable:1 pad:7 | pad 8 |
                      counter:4 pad:4 | crc |
"""

from __future__ import annotations

import pytest
from neurotrack.service.canbus.codec import CanCodec
from neurotrack.service.transports.base import TransportCounters

from neurotrack.geometry import Command, Pose
from neurotrack.link.canframe import CanLayout, load_frames
from neurotrack.link.e2e import crc8_sae_j1850, frame_crc

XY_ID, THETA_ID, CMD_ID = 0x110, 0x111, 0x120

# x = 1.5 m -> 1500 = 0x0005DC; y = -2.0 m -> -2000 = 0xFFF830 (24-bit two's complement);
# counter 5 in the low nibble of byte 6; CRC over 10 01 DC 05 00 30 F8 FF 05.
POSE_XY_BYTES = bytes.fromhex("DC 05 00 30 F8 FF 05 C0")
# theta = 1.0 rad -> 10000 = 0x2710; v = 0.5 m/s -> 500 = 0x01F4;
# w = -0.25 rad/s -> -250 = 0xFF06; counter 5; CRC over 11 01 10 27 F4 01 06 FF 05.
POSE_THETA_BYTES = bytes.fromhex("10 27 F4 01 06 FF 05 90")
# v = 0.5 m/s -> 0x01F4; w = 0.4 rad/s -> 400 = 0x0190; enable = 1 (bit 32); counter 0;
# CRC over 20 01 F4 01 90 01 01 00 00. The next frame differs only in counter and CRC.
VEL_CMD_BYTES = bytes.fromhex("F4 01 90 01 01 00 00 46")
VEL_CMD_NEXT_BYTES = bytes.fromhex("F4 01 90 01 01 00 01 5B")
# A zero command: every value 0 and enable = 0 (third frame: counter 2).
VEL_CMD_STOP_BYTES = bytes.fromhex("00 00 00 00 00 00 02 25")


@pytest.mark.parametrize(("data", "crc"), [
    (b"123456789", 0x4B),  # the check value of CRC-8 SAE J1850
    (bytes.fromhex("00000000"), 0x59),  # AUTOSAR SWS CRC Library, CRC8 test vectors
    (bytes.fromhex("F20183"), 0x37),
    (bytes.fromhex("0FAA0055"), 0x79),
    (bytes.fromhex("00FF5511"), 0xB8),
    (bytes.fromhex("332255AABBCCDDEEFF"), 0xCB),
    (bytes.fromhex("926B55"), 0x8C),
    (bytes.fromhex("FFFFFFFF"), 0x74),
])
def test_the_crc_is_crc8_sae_j1850_to_its_published_values(data: bytes, crc: int) -> None:
    assert crc8_sae_j1850(data) == crc


@pytest.mark.parametrize(("frame_id", "data"), [
    (XY_ID, POSE_XY_BYTES), (THETA_ID, POSE_THETA_BYTES), (CMD_ID, VEL_CMD_BYTES),
    (CMD_ID, VEL_CMD_NEXT_BYTES), (CMD_ID, VEL_CMD_STOP_BYTES),
])
def test_each_pinned_frame_carries_the_crc_of_its_id_and_first_seven_bytes(
        frame_id: int, data: bytes) -> None:
    assert frame_crc(frame_id, data) == data[7]


# -- the daemon's end (neurotrack.service.canbus.codec) --------------------------


def _daemon_codec() -> tuple[CanCodec, TransportCounters]:
    counters = TransportCounters()
    return CanCodec(CanLayout(), counters), counters


def test_the_daemon_sends_vel_cmd_as_the_dbc_lays_it_out() -> None:
    codec, _ = _daemon_codec()
    assert codec.encode_command(Command(0.5, 0.4)) == VEL_CMD_BYTES
    assert codec.encode_command(Command(0.5, 0.4)) == VEL_CMD_NEXT_BYTES
    assert codec.encode_command(Command(0.0, 0.0)) == VEL_CMD_STOP_BYTES


def test_the_daemon_reads_the_pinned_pose_frames() -> None:
    codec, counters = _daemon_codec()
    assert codec.feed(XY_ID, False, POSE_XY_BYTES, 0.0) is None  # waits for its pair
    pose = codec.feed(THETA_ID, False, POSE_THETA_BYTES, 0.0)
    assert pose == Pose(1.5, -2.0, 1.0)
    assert counters.poses_rejected == 0
    assert counters.extra == {}


def test_the_daemon_s_rover_view_writes_the_pinned_pose_frames() -> None:
    codec, _ = _daemon_codec()
    assert codec.encode_pose(Pose(1.5, -2.0, 1.0), 5, {"v_mps": 0.5, "w_rad_s": -0.25}) == (
        POSE_XY_BYTES, POSE_THETA_BYTES)


# -- the simulated rover's end: the shared frames (neurotrack.link.canframe) ------


def test_the_rover_sends_pose_frames_as_the_dbc_lays_them_out() -> None:
    frames = load_frames(CanLayout())
    assert frames.pose_xy.encode({"x_m": 1.5, "y_m": -2.0}, 5) == POSE_XY_BYTES
    assert frames.pose_theta.encode({"theta_rad": 1.0, "v_mps": 0.5, "w_rad_s": -0.25}, 5) == (
        POSE_THETA_BYTES)
    assert frames.encode_pose(Pose(1.5, -2.0, 1.0), 5, {"v_mps": 0.5, "w_rad_s": -0.25}) == (
        POSE_XY_BYTES, POSE_THETA_BYTES)


def test_the_rover_reads_the_pinned_vel_cmd_frames() -> None:
    frames = load_frames(CanLayout())
    cmd = frames.command
    assert cmd.verify(VEL_CMD_BYTES) == (0, {"v_mps": 0.5, "w_rad_s": 0.4, "enable": 1.0})
    assert cmd.verify(VEL_CMD_STOP_BYTES) == (2, {"v_mps": 0.0, "w_rad_s": 0.0, "enable": 0.0})
    assert frames.command_from(cmd.verify(VEL_CMD_BYTES)[1]) == Command(0.5, 0.4)
    assert frames.command_from(cmd.verify(VEL_CMD_STOP_BYTES)[1]) == Command(0.0, 0.0)
