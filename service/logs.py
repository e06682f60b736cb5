"""How the daemon logs: one line per event, a syslog priority for the journal, no floods.

Lines are ``LEVEL logger key=value ...`` on stderr. Under systemd, stderr is a
stream into journald, which files every line at the unit's default priority
(info) unless the line starts with a ``<N>`` syslog prefix (sd-daemon(3)); then
``journalctl -p warning`` shows only warnings and worse. The prefix is written
only when stderr *is* the journal: ``JOURNAL_STREAM`` holds the ``device:inode``
of the stream systemd connected, and it must match stderr's (a child of the
service whose stderr was redirected to a file inherits the variable, and must not
get prefixes), as systemd.exec(5) says to check. Each line of a multi-line record
(a traceback) carries the prefix, since journald reads every line as one entry.

A condition that repeats (a rejected pose, a failing send, an overrun) is logged
when it starts and then at most once every ``period_s`` with the number of
repeats in between (:class:`RateLimitedLog`): a link that is down for a day
costs a few thousand lines, not one per tick.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Mapping
from typing import TextIO

#: logging level -> syslog priority (sd-daemon(3): <3> error ... <7> debug)
SYSLOG_PRIORITY = {
    logging.CRITICAL: 2,
    logging.ERROR: 3,
    logging.WARNING: 4,
    logging.INFO: 6,
    logging.DEBUG: 7,
}
LINE_FORMAT = "%(levelname)s %(name)s %(message)s"
REPEAT_PERIOD_S = 30.0  # a repeated condition is logged at most this often [real s]


def syslog_priority(levelno: int) -> int:
    """The syslog priority of a logging level (levels between two map to the lower)."""
    for level in sorted(SYSLOG_PRIORITY, reverse=True):
        if levelno >= level:
            return SYSLOG_PRIORITY[level]
    return SYSLOG_PRIORITY[logging.DEBUG]


class JournalFormatter(logging.Formatter):
    """Prefixes every line of a record with its ``<N>`` syslog priority."""

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{syslog_priority(record.levelno)}>"
        return "\n".join(prefix + line for line in super().format(record).split("\n"))


def stream_is_journal(stream: TextIO, environ: Mapping[str, str] = os.environ) -> bool:
    """True if ``stream`` is the journald stream systemd named in ``JOURNAL_STREAM``."""
    spec = environ.get("JOURNAL_STREAM", "")
    device, sep, inode = spec.partition(":")
    if not sep or not device.isdigit() or not inode.isdigit():
        return False
    try:
        stat = os.fstat(stream.fileno())
    except (OSError, ValueError):  # no file descriptor (a StringIO), or closed
        return False
    return (stat.st_dev, stat.st_ino) == (int(device), int(inode))


def setup_logging(level: str, stream: TextIO | None = None,
                  environ: Mapping[str, str] = os.environ) -> None:
    """Send the daemon's log lines to ``stream`` (stderr), with priorities under journald.

    Args:
        level: debug | info | warning | error.
        stream: where lines go (default: stderr at call time).
        environ: the environment (``JOURNAL_STREAM``).
    """
    out = sys.stderr if stream is None else stream
    handler = logging.StreamHandler(out)
    journal = stream_is_journal(out, environ)
    handler.setFormatter(JournalFormatter(LINE_FORMAT) if journal else
                         logging.Formatter(LINE_FORMAT))
    logging.basicConfig(level=getattr(logging, level.upper()), handlers=[handler], force=True)


class RateLimitedLog:
    """Logs a repeated event when it starts, then at most once per ``period_s`` with a count.

    Args:
        logger: where lines go.
        period_s: least time between two lines of one event [s].
        clock: monotonic seconds (real time by default; a fake clock in tests).
    """

    def __init__(self, logger: logging.Logger, period_s: float = REPEAT_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._period_s = period_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def log(self, level: int, event: str, fmt: str = "", *args: object) -> bool:
        """Log ``event=<event> <fmt % args>`` unless the event was logged within the period.

        Returns:
            True if a line was written.
        """
        now = self._clock()
        last = self._last.get(event)
        if last is not None and now - last < self._period_s:
            self._suppressed[event] = self._suppressed.get(event, 0) + 1
            return False
        self._last[event] = now
        suppressed = self._suppressed.pop(event, 0)
        tail = f" suppressed={suppressed}" if suppressed else ""
        self._logger.log(level, f"event={event} {fmt}{tail}".rstrip(), *args)
        return True

    def suppressed(self, event: str) -> int:
        """Occurrences of ``event`` not logged since its last line."""
        return self._suppressed.get(event, 0)
