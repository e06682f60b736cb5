"""The daemon's log lines: syslog priorities for the journal, repeated conditions rate-limited."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest
from neurotrack.service.logs import (
    JournalFormatter,
    RateLimitedLog,
    stream_is_journal,
    syslog_priority,
)


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _record(level: int, msg: str) -> logging.LogRecord:
    return logging.LogRecord("neurotrack.daemon", level, __file__, 1, msg, None, None)


@pytest.mark.parametrize(("level", "priority"), [
    (logging.CRITICAL, 2), (logging.ERROR, 3), (logging.WARNING, 4), (logging.INFO, 6),
    (logging.DEBUG, 7), (logging.INFO + 5, 6), (logging.WARNING - 1, 6), (1, 7),
])
def test_each_logging_level_maps_to_its_syslog_priority(level: int, priority: int) -> None:
    assert syslog_priority(level) == priority


def test_every_line_of_a_multi_line_record_carries_the_prefix() -> None:
    text = JournalFormatter("%(levelname)s %(message)s").format(
        _record(logging.ERROR, "event=x\nTraceback line"))
    assert text.split("\n") == ["<3>ERROR event=x", "<3>Traceback line"]


def test_a_stream_is_the_journal_only_if_its_device_and_inode_match(tmp_path: Path) -> None:
    path = tmp_path / "stderr"
    other = tmp_path / "other"
    other.write_text("")
    with path.open("w") as stream:
        st = path.stat()
        assert stream_is_journal(stream, {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"})
        st_other = other.stat()
        assert not stream_is_journal(stream, {"JOURNAL_STREAM":
                                              f"{st_other.st_dev}:{st_other.st_ino}"})
        assert not stream_is_journal(stream, {})
        assert not stream_is_journal(stream, {"JOURNAL_STREAM": "garbage"})
    assert not stream_is_journal(io.StringIO(), {"JOURNAL_STREAM": "1:2"})


def _limited(period_s: float = 30.0) -> tuple[RateLimitedLog, FakeClock, list[str]]:
    clock = FakeClock()
    lines: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(record.getMessage())

    logger = logging.getLogger(f"test_logs.{id(lines)}")
    logger.propagate = False
    logger.addHandler(Collect())
    logger.setLevel(logging.DEBUG)
    return RateLimitedLog(logger, period_s, clock), clock, lines


def test_a_repeated_condition_is_logged_on_entry_then_every_30_s_with_a_count() -> None:
    log, clock, lines = _limited()
    for i in range(3000):  # 50 Hz for 60 s
        clock.t = 100.0 + i / 50
        log.log(logging.WARNING, "pose_rejected", "reason=%r", "jump")
    assert lines == ["event=pose_rejected reason='jump'",
                     "event=pose_rejected reason='jump' suppressed=1499",
                     ]  # the third line would come at t = 60 s, after the loop
    assert log.suppressed("pose_rejected") == 1499


def test_different_events_are_limited_separately() -> None:
    log, _clock, lines = _limited()
    log.log(logging.INFO, "a")
    log.log(logging.INFO, "b")
    log.log(logging.INFO, "a")
    assert lines == ["event=a", "event=b"]
