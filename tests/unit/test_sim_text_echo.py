"""The simulator's STATUSTEXT echo: every text shown, quick repeats counted not reprinted."""

from __future__ import annotations

import logging

import pytest
from neurotrack.sim.text_echo import TextEcho

LOGGER = "neurotrack.sim.test_echo"


def _lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER]


def test_a_text_is_printed_with_its_time_and_severity(caplog: pytest.LogCaptureFixture) -> None:
    echo = TextEcho(logging.getLogger(LOGGER))
    with caplog.at_level(logging.INFO, logger=LOGGER):
        echo(9.739, 4, "target not received last 3secs, stopping")
    assert _lines(caplog) == ["t=9.739 STATUSTEXT (warning) target not received last 3secs, "
                              "stopping"]


def test_repeats_within_the_window_are_counted_and_reported_with_the_next_one(
    caplog: pytest.LogCaptureFixture,
) -> None:
    echo = TextEcho(logging.getLogger(LOGGER), repeat_s=5.0)
    with caplog.at_level(logging.INFO, logger=LOGGER):
        for k in range(250):  # a setpoint rejected at 50 Hz for 5 s
            echo(1.0 + k * 0.02, 6, "bad mask")
        echo(2.0, 2, "other")  # a different text is not held back by it
        echo(6.5, 6, "bad mask")
    assert _lines(caplog) == [
        "t=1.000 STATUSTEXT (info) bad mask",
        "t=2.000 STATUSTEXT (critical) other",
        "t=6.500 STATUSTEXT (info) bad mask [249 more since t=1.000]",
    ]


def test_at_debug_every_repeat_is_printed(caplog: pytest.LogCaptureFixture) -> None:
    echo = TextEcho(logging.getLogger(LOGGER))
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        for k in range(3):
            echo(float(k), 9, "x")
    assert _lines(caplog) == [f"t={k}.000 STATUSTEXT (9) x" for k in range(3)]


def test_many_distinct_texts_do_not_grow_memory_without_bound() -> None:
    echo = TextEcho(logging.getLogger(LOGGER))
    for k in range(10_000):
        echo(0.0, 6, f"No ap_message for mavlink id ({k})")
    assert echo.texts_remembered <= 64
