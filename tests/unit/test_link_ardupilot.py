"""ArduPilot Rover's facts as both ends use them (neurotrack.link.ardupilot).

The stream-rate cases are the COMMAND_ACKs seen on ArduPilot's own Rover SITL
(/work/shared/ardupilot/ardurover, SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED, one
run per SCHED_LOOP_RATE): they pin the rule to what the real autopilot answered.
"""

from __future__ import annotations

import math

import pytest

from neurotrack.link import ardupilot as ap

ACCEPTED, DENIED = 0, 2  # MAV_RESULT

# (SCHED_LOOP_RATE [Hz], interval [us], ACK result) as answered by ArduPilot Rover SITL.
SEEN_ON_ROVER_SITL = [
    (50, 20000.0, DENIED),  # 50 Hz: the daemon's old default
    (50, 25000.0, ACCEPTED),  # 40 Hz, the fastest
    (50, 23980.8, DENIED),  # 41.7 Hz
    (50, 24038.5, DENIED),  # 41.6 Hz
    (50, 24937.7, DENIED),  # 40.1 Hz
    (50, 24999.0, DENIED),
    (50, 25641.0, ACCEPTED),  # 39 Hz
    (50, 25999.0, ACCEPTED),
    (50, 1000000.0, ACCEPTED),  # 1 Hz
    (50, 0.0, ACCEPTED),  # the default rate
    (50, -1.0, ACCEPTED),  # stop the stream
    (50, -2.0, DENIED),
    (50, 1.0, DENIED),
    (60, 19999.0, DENIED), (60, 20000.0, ACCEPTED), (60, 20999.0, ACCEPTED),
    (100, 10000.0, DENIED), (100, 11999.0, DENIED), (100, 12000.0, ACCEPTED),
    (100, 12345.7, ACCEPTED),  # 81 Hz: above 0.8 x 100 Hz, and still accepted
    (130, 8999.0, DENIED), (130, 9000.0, ACCEPTED),
    (200, 5999.0, DENIED), (200, 6000.0, ACCEPTED),
    (400, 2999.0, DENIED), (400, 3000.0, ACCEPTED),
]


@pytest.mark.parametrize(("loop_hz", "interval_us", "result"), SEEN_ON_ROVER_SITL)
def test_the_stream_rate_rule_answers_as_rover_sitl_did(loop_hz: int, interval_us: float,
                                                         result: int) -> None:
    assert ap.message_interval_result(interval_us, loop_hz) == result


def test_at_rovers_default_loop_rate_40_hz_is_the_fastest_stream() -> None:
    assert ap.SCHED_LOOP_RATE_HZ == 50
    assert ap.fastest_stream_rate_hz() == 40.0
    assert ap.message_interval_result(ap.interval_us_for(40.0)) == ACCEPTED
    assert ap.message_interval_result(ap.interval_us_for(50.0)) == DENIED


def test_the_rule_is_not_interval_ms_times_800_below_the_loop_period() -> None:
    # That form (PROTOCOL_NOTES) agrees at 50 Hz but would deny 12 ms at 100 Hz
    # (12 * 800 = 9600 < 10000 us), which Rover SITL accepted.
    assert 12 * 800 < 1e6 / 100
    assert ap.message_interval_result(12000.0, 100) == ACCEPTED
    assert ap.min_message_interval_ms(100) == 12


@pytest.mark.parametrize("bad", [0, -50, 50.0, True])
def test_a_loop_rate_that_is_not_a_positive_integer_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="SCHED_LOOP_RATE"):
        ap.min_message_interval_ms(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_interval_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="finite"):
        ap.message_interval_result(bad)


@pytest.mark.parametrize(("rate_hz", "us"), [(50.0, 20000), (40.0, 25000), (30.0, 33333)])
def test_interval_us_for_a_rate(rate_hz: float, us: int) -> None:
    assert ap.interval_us_for(rate_hz) == us


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_interval_us_for_refuses_a_rate_that_is_not_positive(bad: float) -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        ap.interval_us_for(bad)


def test_the_mode_table_is_pymavlinks_with_learning() -> None:
    assert ap.MODE_NAMES[15] == "GUIDED"
    assert ap.MODE_NAMES[2] == "LEARNING"  # missing from both of our old copies
    assert ap.MODE_NUMBERS["SMART_RTL"] == 12
    assert ap.GUIDED_MODE == 15
    assert ap.mode_name(4) == "HOLD"
    assert ap.mode_name(99) == "MODE_99"


def test_learning_and_initialising_cannot_be_selected() -> None:
    # Rover SITL answers DO_SET_MODE 2 with MAV_RESULT_FAILED; INITIALISING is a state.
    assert "LEARNING" not in ap.SELECTABLE_MODES
    assert "INITIALISING" not in ap.SELECTABLE_MODES
    assert ap.SELECTABLE_MODES == ("MANUAL", "ACRO", "STEERING", "HOLD", "LOITER", "FOLLOW",
                                   "SIMPLE", "DOCK", "CIRCLE", "AUTO", "RTL", "SMART_RTL",
                                   "GUIDED")
    assert (*ap.SELECTABLE_MODES, "INITIALISING") == ap.VEHICLE_MODES


def test_the_setpoint_is_vx_vy_yaw_rate_in_body_ned() -> None:
    assert ap.VELOCITY_YAW_RATE_MASK == 0x05E7  # 1511
    used = {3: "vx", 4: "vy", 11: "yaw_rate"}  # bit -> field used (its IGNORE bit clear)
    assert all(not ap.VELOCITY_YAW_RATE_MASK & (1 << bit) for bit in used)
    assert ap.SETPOINT_FRAME == 8
    assert ap.GUIDED_TIMEOUT_S == 3.0


def test_the_identities() -> None:
    assert ap.AUTOPILOT_IDS == (1, 1)
    assert ap.COMPANION_COMPONENT == 191
    assert ap.ARMED_FLAG == 128
