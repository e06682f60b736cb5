"""The CAN frames of both ends: round trips, CRC and counter rules, DBC validation.

Both ends encode and check frames with the link layer's ``neurotrack.link.canframe``;
the daemon's codec (``neurotrack.service.canbus.codec``) adds pairing and counters,
the simulated rover (``neurotrack.sim.can_rover``) its command handling. The wire
format itself is pinned to fixed bytes in test_can_frames_pinned.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.service.canbus.codec import CanCodec
from neurotrack.service.canbus.transport import CanTransport
from neurotrack.service.config import CanConfig, Config, LinkConfig
from neurotrack.service.errors import ConfigError
from neurotrack.service.transports.base import TransportCounters
from neurotrack.sim.can_rover import CanRover
from neurotrack.sim.plant import Plant, PlantConfig

from neurotrack.geometry import Command, Pose
from neurotrack.link.canframe import (
    DEFAULT_DBC_PATH,
    CanEncodeError,
    CanLayout,
    CanLayoutError,
    ProtectedFrame,
    load_frames,
)
from neurotrack.link.clock import FakeClock
from neurotrack.link.e2e import frame_crc

XY_ID, THETA_ID, CMD_ID = 0x110, 0x111, 0x120
POS_LSB_M = 0.001
THETA_LSB_RAD = 0.0001
SPEED_LSB = 0.001


def make_codec(**layout: str) -> tuple[CanCodec, TransportCounters]:
    counters = TransportCounters()
    return CanCodec(CanLayout(**layout), counters), counters


def rover_frames() -> tuple[ProtectedFrame, ProtectedFrame, ProtectedFrame]:
    frames = load_frames(CanLayout())
    return frames.pose_xy, frames.pose_theta, frames.command


def feed_pose(codec: CanCodec, pose: Pose, counter: int, now_s: float = 0.0) -> Pose | None:
    xy, theta = codec.encode_pose(pose, counter)
    assert codec.feed(XY_ID, False, xy, now_s) is None
    return codec.feed(THETA_ID, False, theta, now_s)


def test_the_default_dbc_ships_in_the_package_and_is_the_deploy_file() -> None:
    # deploy/rover.dbc is a link to the packaged copy, so the two cannot drift apart
    # and a plain (non-editable) install still finds its default layout.
    deploy = Path(__file__).resolve().parents[2] / "deploy" / "rover.dbc"
    assert deploy.resolve() == DEFAULT_DBC_PATH.resolve()
    assert DEFAULT_DBC_PATH.is_file()
    assert "neurotrack" in DEFAULT_DBC_PATH.parts


def test_pose_round_trips_through_its_two_frames() -> None:
    codec, counters = make_codec()
    pose = feed_pose(codec, Pose(12.3456, -7.0004, -2.5), counter=5)
    assert pose is not None
    assert pose.x == pytest.approx(12.3456, abs=POS_LSB_M / 2 + 1e-9)
    assert pose.y == pytest.approx(-7.0004, abs=POS_LSB_M / 2 + 1e-9)
    assert pose.theta == pytest.approx(-2.5, abs=THETA_LSB_RAD / 2 + 1e-9)
    assert counters.poses_rejected == 0
    assert counters.extra == {}


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-8000.0, 8000.0),
    y=st.floats(-8000.0, 8000.0),
    theta=st.floats(-math.pi, math.pi),
)
def test_any_pose_in_range_round_trips_within_half_an_lsb(x: float, y: float, theta: float) -> None:
    codec, _ = make_codec()
    pose = feed_pose(codec, Pose(x, y, theta), counter=0)
    assert pose is not None
    assert abs(pose.x - x) <= POS_LSB_M / 2 + 1e-9
    assert abs(pose.y - y) <= POS_LSB_M / 2 + 1e-9
    # theta is wrapped to (-pi, pi] after decoding: compare on the circle
    assert abs(math.remainder(pose.theta - theta, 2 * math.pi)) <= THETA_LSB_RAD / 2 + 1e-9
    assert -math.pi < pose.theta <= math.pi


def test_pose_halves_pair_in_either_order() -> None:
    codec, counters = make_codec()
    xy, theta = codec.encode_pose(Pose(1.0, 2.0, 0.5), counter=9)
    assert codec.feed(THETA_ID, False, theta, 0.0) is None
    pose = codec.feed(XY_ID, False, xy, 0.001)
    assert pose == Pose(1.0, 2.0, 0.5)
    assert counters.poses_rejected == 0


def test_command_round_trip_sets_enable_only_for_motion() -> None:
    codec, _ = make_codec()
    moving = codec.command.verify(codec.encode_command(Command(0.75, -1.25)))
    stopped = codec.command.verify(codec.encode_command(Command(0.0, 0.0)))
    assert moving[1]["v_mps"] == pytest.approx(0.75, abs=SPEED_LSB / 2)
    assert moving[1]["w_rad_s"] == pytest.approx(-1.25, abs=SPEED_LSB / 2)
    assert moving[1]["enable"] == 1.0
    assert stopped[1]["enable"] == 0.0
    assert (moving[0], stopped[0]) == (0, 1)  # the command counter rolls per frame


def test_command_counter_rolls_over_modulo_16() -> None:
    codec, _ = make_codec()
    counters = [codec.command.verify(codec.encode_command(Command(0.1, 0.0)))[0] for _ in range(33)]
    assert counters == [i % 16 for i in range(33)]


def test_every_single_bit_flip_is_caught_by_the_crc() -> None:
    codec, counters = make_codec()
    xy, _ = codec.encode_pose(Pose(3.0, 4.0, 0.0), counter=1)
    for bit in range(64):
        flipped = bytearray(xy)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert codec.feed(XY_ID, False, bytes(flipped), 0.0) is None
    assert counters.extra == {"crc_errors": 64}
    assert counters.poses_rejected == 64


def test_the_crc_covers_the_frame_id() -> None:
    codec, counters = make_codec()
    xy, theta = codec.encode_pose(Pose(3.0, 4.0, 0.0), counter=1)
    # Each payload is a good frame of its own id, but not of the other.
    assert codec.feed(THETA_ID, False, xy, 0.0) is None
    assert codec.feed(XY_ID, False, theta, 0.0) is None
    assert counters.extra == {"crc_errors": 2}
    # The sim rover rejects a command payload that arrives on a pose id, and vice versa.
    _, _, sim_cmd = rover_frames()
    assert sim_cmd.verify(codec.encode_command(Command(0.2, 0.0)))[1]["v_mps"] == pytest.approx(0.2)
    assert frame_crc(CMD_ID, xy) != xy[7]


def test_a_repeated_counter_is_rejected() -> None:
    codec, counters = make_codec()
    assert feed_pose(codec, Pose(1.0, 1.0, 0.0), counter=3) is not None
    xy, theta = codec.encode_pose(Pose(1.1, 1.0, 0.0), counter=3)
    assert codec.feed(XY_ID, False, xy, 0.02) is None
    assert codec.feed(THETA_ID, False, theta, 0.02) is None
    assert counters.extra["counter_repeats"] == 2
    assert counters.poses_rejected == 2
    # The next counter is accepted again.
    assert feed_pose(codec, Pose(1.2, 1.0, 0.0), counter=4, now_s=0.04) is not None


def test_a_counter_gap_is_accepted_and_counted() -> None:
    codec, counters = make_codec()
    assert feed_pose(codec, Pose(1.0, 1.0, 0.0), counter=14) is not None
    pose = feed_pose(codec, Pose(1.5, 1.0, 0.0), counter=2, now_s=0.1)  # 15, 0, 1 lost
    assert pose == Pose(1.5, 1.0, 0.0)
    assert counters.extra == {"counter_gaps": 2}  # one per frame id
    assert counters.poses_rejected == 0


def test_an_unpaired_half_is_rejected_and_counted() -> None:
    codec, counters = make_codec()
    xy0, _ = codec.encode_pose(Pose(1.0, 1.0, 0.0), counter=0)
    xy1, theta1 = codec.encode_pose(Pose(2.0, 1.0, 0.0), counter=1)
    assert codec.feed(XY_ID, False, xy0, 0.0) is None  # its POSE_THETA is lost
    assert codec.feed(XY_ID, False, xy1, 0.02) is None
    assert counters.extra == {"unpaired_halves": 1}
    assert codec.feed(THETA_ID, False, theta1, 0.02) == Pose(2.0, 1.0, 0.0)


def test_halves_further_apart_than_the_pair_window_do_not_pair() -> None:
    codec, counters = make_codec()
    xy, theta = codec.encode_pose(Pose(1.0, 1.0, 0.0), counter=0)
    assert codec.feed(XY_ID, False, xy, 0.0) is None
    assert codec.feed(THETA_ID, False, theta, codec.pair_window_s + 0.01) is None
    assert counters.poses_received == 0


def test_a_frame_of_the_wrong_length_is_malformed() -> None:
    codec, counters = make_codec()
    xy, _ = codec.encode_pose(Pose(1.0, 1.0, 0.0), counter=0)
    assert codec.feed(XY_ID, False, xy[:7], 0.0) is None
    assert counters.extra == {"malformed_frames": 1}


def test_other_ids_and_extended_twins_are_ignored_not_counted() -> None:
    codec, counters = make_codec()
    xy, _ = codec.encode_pose(Pose(1.0, 1.0, 0.0), counter=0)
    assert codec.feed(0x7FF, False, xy, 0.0) is None
    assert codec.feed(XY_ID, True, xy, 0.0) is None  # 29-bit id 0x110 is another frame
    assert counters.poses_rejected == 0
    assert counters.extra == {}


def test_values_outside_the_dbc_range_are_refused_at_encode_time() -> None:
    codec, _ = make_codec()
    with pytest.raises(ValueError, match="x_m"):
        codec.encode_pose(Pose(8388.7, 0.0, 0.0), counter=0)
    with pytest.raises(ValueError, match="v_mps"):
        codec.encode_command(Command(40.0, 0.0))
    with pytest.raises(ValueError, match="w_rad_s"):
        codec.encode_command(Command(0.0, -33.0))
    with pytest.raises(ValueError, match="non-finite"):
        codec.encode_command(Command(math.nan, 0.0))
    # A refused command does not use up a counter value.
    assert codec.command.verify(codec.encode_command(Command(0.1, 0.0)))[0] == 0


def test_the_rover_refuses_out_of_range_poses_at_encode_time() -> None:
    xy, _, _ = rover_frames()
    with pytest.raises(ValueError, match="y_m"):
        xy.encode({"x_m": 0.0, "y_m": -9000.0}, 0)


def test_rover_pose_frames_decode_in_the_daemon_and_daemon_commands_in_the_rover() -> None:
    codec, counters = make_codec()
    xy, theta, cmd = rover_frames()
    xy_data = xy.encode({"x_m": -4.25, "y_m": 100.5}, 7)
    theta_data = theta.encode({"theta_rad": 3.1, "v_mps": 0.5, "w_rad_s": -0.25}, 7)
    assert codec.feed(XY_ID, False, xy_data, 0.0) is None
    assert codec.feed(THETA_ID, False, theta_data, 0.0) == Pose(-4.25, 100.5, 3.1)
    counter, values = cmd.verify(codec.encode_command(Command(1.5, 0.25)))
    assert counter == 0
    assert values == {"v_mps": 1.5, "w_rad_s": 0.25, "enable": 1.0}
    assert counters.poses_rejected == 0


# -- DBC validation ---------------------------------------------------------------

_BAD_DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 272 POSE_XY: 8 A
 SG_ x_m : 0|24@1- (0.001,0) [-8388.608|8388.607] "m" B
 SG_ y_m : 24|24@1- (0.001,0) [-8388.608|8388.607] "m" B
 SG_ counter : 48|4@1+ (1,0) [0|15] "" B
 SG_ crc : 52|8@1+ (1,0) [0|255] "" B
BO_ 273 POSE_THETA: 8 A
 SG_ theta_rad : 0|16@1- (0.0001,0) [-3.2768|3.2767] "rad" B
 SG_ counter : 48|3@1+ (1,0) [0|7] "" B
 SG_ crc : 56|8@1+ (1,0) [0|255] "" B
"""


def test_missing_frames_and_signals_are_named_with_their_setting(tmp_path: Path) -> None:
    with pytest.raises(CanLayoutError) as info:
        CanCodec(CanLayout(command_frame="MOTOR_CMD", x_signal="east_m"), TransportCounters())
    keys = [key for key, _ in info.value.problems]
    assert keys == ["x_signal", "command_frame"]
    text = str(info.value)
    assert "'east_m' is not in frame 'POSE_XY'" in text
    assert "'MOTOR_CMD' is not in the DBC" in text
    assert "VEL_CMD" in text  # the frames that do exist are listed
    assert str(DEFAULT_DBC_PATH) in text


def test_a_crc_that_is_not_a_whole_byte_and_a_short_counter_are_refused(tmp_path: Path) -> None:
    dbc = tmp_path / "bad.dbc"
    dbc.write_text(_BAD_DBC)
    with pytest.raises(CanLayoutError) as info:
        CanCodec(CanLayout(dbc_path=str(dbc)), TransportCounters())
    problems = dict(info.value.problems)
    assert "POSE_XY.crc must be one whole byte" in problems["crc_signal"]
    assert "POSE_THETA.counter must be a 4-bit" in problems["counter_signal"]
    assert "'VEL_CMD' is not in the DBC" in problems["command_frame"]


def test_the_rover_refuses_a_dbc_without_its_layout_naming_every_setting(tmp_path: Path) -> None:
    # The same checks and messages as the daemon's (the sim's own copy named only the
    # first problem and did not check that the CRC and counter are unscaled).
    dbc = tmp_path / "bad.dbc"
    dbc.write_text(_BAD_DBC)
    plant = Plant(PlantConfig())
    with pytest.raises(CanLayoutError) as info:
        CanRover(plant, None, dbc_path=dbc, clock=FakeClock())  # type: ignore[arg-type]
    assert [key for key, _ in info.value.problems] == ["crc_signal", "counter_signal",
                                                       "command_frame"]
    with pytest.raises(CanLayoutError, match="'DRIVE' is not in the DBC"):
        CanRover(plant, None, clock=FakeClock(),  # type: ignore[arg-type]
                 layout=CanLayout(command_frame="DRIVE"))


def test_a_non_finite_value_is_refused_at_encode_time_by_both_ends() -> None:
    # cantools raises OverflowError for inf, which neither old copy caught: the sim's
    # pose publisher would have died on an infinite pose.
    xy, theta, _ = rover_frames()
    for value in (math.inf, -math.inf, math.nan):
        with pytest.raises(CanEncodeError, match="non-finite x_m"):
            xy.encode({"x_m": value, "y_m": 0.0}, 0)
    with pytest.raises(CanEncodeError, match="non-finite"):
        theta.encode({"theta_rad": 0.0, "v_mps": math.inf, "w_rad_s": 0.0}, 0)


def test_a_value_beyond_the_raw_bits_is_refused_even_when_the_dbc_names_no_range(
        tmp_path: Path) -> None:
    dbc = tmp_path / "norange.dbc"
    dbc.write_text(DEFAULT_DBC_PATH.read_text().replace(
        'SG_ v_mps : 0|16@1- (0.001,0) [-32.768|32.767] "m/s" ROVER',
        'SG_ v_mps : 0|16@1- (0.001,0) [0|0] "m/s" ROVER'))
    codec, _ = make_codec(dbc_path=str(dbc))
    assert codec.command.verify(codec.encode_command(Command(32.767, 0.0)))[1]["v_mps"] == (
        pytest.approx(32.767))
    with pytest.raises(CanEncodeError, match="VEL_CMD"):  # 40000 does not fit 16 bits
        codec.encode_command(Command(40.0, 0.0))


def test_an_unreadable_dbc_is_reported_with_its_path(tmp_path: Path) -> None:
    missing = tmp_path / "nope.dbc"
    with pytest.raises(CanLayoutError, match=r"nope\.dbc") as info:
        CanCodec(CanLayout(dbc_path=str(missing)), TransportCounters())
    assert [key for key, _ in info.value.problems] == ["dbc_path"]
    garbage = tmp_path / "garbage.dbc"
    garbage.write_text("BO_ this is not a dbc\n")
    with pytest.raises(CanLayoutError, match="cannot load"):
        CanCodec(CanLayout(dbc_path=str(garbage)), TransportCounters())


def test_pose_and_command_frames_must_be_distinct() -> None:
    with pytest.raises(CanLayoutError, match="three distinct frames"):
        CanCodec(CanLayout(command_frame="POSE_XY"), TransportCounters())


def test_daemon_config_problems_become_config_errors_keyed_by_setting() -> None:
    config = Config(
        link=LinkConfig(url="can:virtual:nt-codec-test"),
        can=CanConfig(crc_signal="checksum", pose_theta_frame="HEADING"),
    )
    with pytest.raises(ConfigError) as info:
        CanTransport.from_config(config, clock=_NoClock())
    assert set(info.value.keys) == {"can.crc_signal", "can.pose_theta_frame"}


def test_a_default_config_builds_a_transport_on_the_default_dbc() -> None:
    config = Config(link=LinkConfig(url="can:virtual:nt-codec-test"))
    transport = CanTransport.from_config(config, clock=_NoClock())
    assert transport.codec.layout.dbc_path == str(DEFAULT_DBC_PATH)
    assert (transport.bus_settings.interface, transport.bus_settings.channel) == (
        "virtual",
        "nt-codec-test",
    )
    assert not transport.is_open


_FLOAT_DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 272 POSE_XY: 8 A
 SG_ x_m : 0|32@1- (1,0) [-1000|1000] "m" B
 SG_ y_m : 32|16@1- (0.001,0) [-32.768|32.767] "m" B
 SG_ counter : 48|4@1+ (1,0) [0|15] "" B
 SG_ crc : 56|8@1+ (1,0) [0|255] "" B
BO_ 273 POSE_THETA: 8 A
 SG_ theta_rad : 0|16@1- (0.0001,0) [-3.2768|3.2767] "rad" B
 SG_ counter : 48|4@1+ (1,0) [0|15] "" B
 SG_ crc : 56|8@1+ (1,0) [0|255] "" B
BO_ 288 VEL_CMD: 8 B
 SG_ v_mps : 0|16@1- (0.001,0) [-32.768|32.767] "m/s" A
 SG_ w_rad_s : 16|16@1- (0.001,0) [-32.768|32.767] "rad/s" A
 SG_ enable : 32|1@1+ (1,0) [0|1] "" A
 SG_ counter : 48|4@1+ (1,0) [0|15] "" A
 SG_ crc : 56|8@1+ (1,0) [0|255] "" A
SIG_VALTYPE_ 272 x_m : 1;
"""


def test_a_non_finite_float_signal_is_rejected_even_with_a_good_crc(tmp_path: Path) -> None:
    import struct

    dbc = tmp_path / "float.dbc"
    dbc.write_text(_FLOAT_DBC)
    codec, counters = make_codec(dbc_path=str(dbc))
    payload = bytearray(struct.pack("<f", math.nan) + b"\x00\x00" + bytes([0, 0]))
    payload[7] = frame_crc(XY_ID, bytes(payload))
    assert codec.feed(XY_ID, False, bytes(payload), 0.0) is None
    assert counters.extra == {"non_finite": 1}
    assert counters.poses_rejected == 1
    # A finite value through the same float signal is fine.
    assert feed_pose(codec, Pose(12.5, 1.0, 0.0), counter=1) == Pose(12.5, 1.0, 0.0)


class _NoClock:
    """A clock that is never read in these tests."""

    def now(self) -> float:
        raise AssertionError("the clock is not read before open()")

    async def sleep_until(self, t: float) -> None:
        raise AssertionError("not used")


def test_pose_frames_sharing_an_id_are_refused(tmp_path: Path) -> None:
    dbc = tmp_path / "dup.dbc"
    dbc.write_text(DEFAULT_DBC_PATH.read_text().replace("BO_ 273 POSE_THETA", "BO_ 272 POSE_THETA"))
    with pytest.raises(CanLayoutError, match="three distinct ids"):
        CanCodec(CanLayout(dbc_path=str(dbc)), TransportCounters())
