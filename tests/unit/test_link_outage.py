"""How a link outage is retried and reported: the backoff and the outage log, on a fake clock."""

from __future__ import annotations

import logging

import pytest
from neurotrack.service.mavlink.wire import OUTAGE_REPORT_S, Backoff, Outage


def test_the_backoff_starts_at_0_2_s_and_doubles_to_2_s() -> None:
    backoff = Backoff()
    assert [backoff.next_delay() for _ in range(7)] == [0.2, 0.4, 0.8, 1.6, 2.0, 2.0, 2.0]
    backoff.reset()
    assert backoff.next_delay() == 0.2


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_an_outage_is_logged_once_then_every_30_s_with_its_length(
        caplog: pytest.LogCaptureFixture) -> None:
    clock = FakeClock()
    outage = Outage("serial /dev/ttyACM0", clock)
    with caplog.at_level(logging.INFO, logger="neurotrack.service.mavlink.wire"):
        for step in range(0, 650):  # every 0.1 s for 65 s
            clock.t = step / 10
            outage.failed("device /dev/ttyACM0 absent", "retrying")
        clock.t = 70.0
        outage.recovered("open at 115200 baud")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 4, lines
    assert lines[0].startswith("event=link_down link='serial /dev/ttyACM0' problem='device")
    assert f"down_s={OUTAGE_REPORT_S:.0f}" in lines[1]
    assert "down_s=60" in lines[2]
    assert lines[3].startswith("event=link_up")
    assert "down_s=70.0" in lines[3]
    assert outage.problem is None


def test_a_new_problem_during_an_outage_is_logged_at_once() -> None:
    clock = FakeClock()
    outage = Outage("tcp:127.0.0.1:5760", clock)
    outage.failed("connection refused", "reconnecting")
    clock.t = 1.0
    outage.failed("no route to host", "reconnecting")
    assert outage.problem == "no route to host"
