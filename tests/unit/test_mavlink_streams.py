"""The stream-rate monitor on fake time: when the MAVLink transport re-requests a stream."""

from __future__ import annotations

import pytest
from neurotrack.service.mavlink.streams import StreamRateMonitor
from pymavlink.dialects.v20 import ardupilotmega as mavlink

LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ATT = mavlink.MAVLINK_MSG_ID_ATTITUDE


def feed(monitor: StreamRateMonitor, msg_id: int, rate_hz: float, t0: float, t1: float) -> None:
    n = int((t1 - t0) * rate_hz)
    for i in range(n):
        monitor.note(msg_id, t0 + i / rate_hz)


def test_monitor_asks_nothing_before_it_is_started_and_everything_when_forced() -> None:
    monitor = StreamRateMonitor([LPN, ATT], rate_hz=50.0)
    assert monitor.poll(100.0) == []
    monitor.force(100.0)
    assert monitor.poll(100.0) == [LPN, ATT]
    assert monitor.poll(100.01) == []


def test_monitor_is_content_with_the_rate_it_asked_for() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=50.0, rerequest_interval_s=2.0)
    monitor.force(0.0)
    monitor.poll(0.0)
    feed(monitor, LPN, 50.0, 0.0, 30.0)
    assert all(monitor.poll(t) == [] for t in (3.0, 10.0, 29.9))
    assert monitor.observed_rate_hz(LPN, 29.9) == pytest.approx(50.0, rel=0.05)


def test_monitor_re_requests_a_slow_stream_only_after_the_request_had_time_to_act() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=50.0, rerequest_interval_s=2.0)  # window 1 s
    monitor.force(0.0)
    monitor.poll(0.0)
    feed(monitor, LPN, 1.0, 0.0, 10.0)  # the vehicle stays at its default 1 Hz
    assert monitor.poll(2.9) == []  # 2 s to act + a 1 s window not yet over
    assert monitor.poll(3.0) == [LPN]
    assert monitor.poll(5.9) == []  # and not again before another 2 s + 1 s
    assert monitor.poll(6.0) == [LPN]


def test_monitor_tolerates_a_rate_just_above_the_fraction() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=20.0, min_fraction=0.5)
    monitor.force(0.0)
    monitor.poll(0.0)
    feed(monitor, LPN, 12.0, 0.0, 10.0)
    assert monitor.poll(9.0) == []
    feed(monitor, LPN, 8.0, 10.0, 20.0)
    assert monitor.poll(19.0) == [LPN]


# ------------------------------------------------------------------ negotiation


def test_each_denial_steps_one_rung_down_and_asks_again_at_once() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=50.0)
    monitor.force(0.0)
    assert monitor.poll(0.0) == [LPN]
    asked = [monitor.rate_for(LPN)]
    for t in (0.1, 0.2):
        assert monitor.on_result(LPN, accepted=False) is None
        assert monitor.poll(t) == [LPN]
        asked.append(monitor.rate_for(LPN))
    assert asked == [50.0, 40.0, 25.0]


def test_the_granted_rate_is_reported_once_with_what_was_denied() -> None:
    monitor = StreamRateMonitor([LPN, ATT], rate_hz=50.0)
    monitor.force(0.0)
    monitor.poll(0.0)
    assert monitor.on_result(LPN, accepted=False) is None
    monitor.poll(0.1)
    grant = monitor.on_result(LPN, accepted=True)
    assert grant is not None
    assert (grant.asked_hz, grant.granted_hz, grant.denied_hz) == (50.0, 40.0, (50.0,))
    assert monitor.granted_hz(LPN) == 40.0
    assert monitor.on_result(LPN, accepted=True) is None  # the same answer again: no news
    assert monitor.granted_hz(ATT) is None  # each stream negotiates for itself


def test_a_stream_denied_on_every_rung_stays_on_the_last_and_is_not_asked_again() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=50.0, rerequest_interval_s=0.5)
    monitor.force(0.0)
    monitor.poll(0.0)
    for t in (0.1, 0.2, 0.3, 0.4):
        monitor.on_result(LPN, accepted=False)
        monitor.poll(t)
    grant = monitor.on_result(LPN, accepted=False)
    assert grant is not None
    assert grant.granted_hz is None
    assert grant.denied_hz == (50.0, 40.0, 25.0, 20.0, 10.0)
    feed(monitor, LPN, 1.0, 0.0, 30.0)  # the autopilot's default 1 Hz
    assert all(monitor.poll(t) == [] for t in (5.0, 10.0, 29.0))


def test_a_slow_stream_is_judged_against_the_granted_rate_not_the_asked_one() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=50.0, rerequest_interval_s=2.0)
    monitor.force(0.0)
    monitor.poll(0.0)
    monitor.on_result(LPN, accepted=False)
    monitor.poll(0.0)
    monitor.on_result(LPN, accepted=True)  # 40 Hz granted
    feed(monitor, LPN, 40.0, 0.0, 10.0)
    assert monitor.poll(9.0) == []  # 40 Hz is all of 40, though only 80 % of 50
    feed(monitor, LPN, 15.0, 10.0, 20.0)  # a GCS lowered it
    assert monitor.poll(19.0) == [LPN]
    assert monitor.rate_for(LPN) == 40.0  # asked again at the granted rate


def test_after_a_reboot_the_stream_is_asked_again_at_its_granted_rung() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=50.0)
    monitor.force(0.0)
    monitor.poll(0.0)
    monitor.on_result(LPN, accepted=False)
    monitor.poll(0.1)
    monitor.on_result(LPN, accepted=True)
    monitor.force(50.0)  # the autopilot rebooted: it forgot the rate, not its loop rate
    assert monitor.poll(50.0) == [LPN]
    assert monitor.rate_for(LPN) == 40.0


def test_a_rate_below_the_ladder_is_the_only_rung() -> None:
    monitor = StreamRateMonitor([LPN], rate_hz=5.0)
    monitor.force(0.0)
    monitor.poll(0.0)
    grant = monitor.on_result(LPN, accepted=False)
    assert grant is not None
    assert grant.denied_hz == (5.0,)
