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
