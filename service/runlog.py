"""The run log: CSV rows of control ticks, for plotting and post-mortems, sized for an SD card.

Columns are pinned in docs/ARCHITECTURE.md (SI units, ENU; empty where there is
no pose or no reference)::

    t,state,pose_x,pose_y,pose_theta,pose_age_s,ref_x,ref_y,ref_theta,ref_v,ref_w,
    e_d,e_l,e_theta,cross_track_m,v_cmd,w_cmd,compute_s,jitter_s

``compute_s`` is the control work of the tick (safety, reference, tracker, final
guard), not the setpoint's send system call; ``jitter_s`` is the tick's start
minus its deadline.

What is written, and when it reaches the disk:

* every tick while the rover is commanded (tracking, stopping); at rest (idle,
  waiting, holding) one row a second, plus the tick of every state change, so a
  day at rest costs kilobytes, not the control rate's megabytes;
* the header at once, then a flush whenever a second (of the daemon clock) has
  passed since the last one and on every state change: a SIGKILL loses at most the
  last second (rows are written by the OS, not fsynced: an SD card is not worn by a
  sync per second, and a power cut may lose what its cache held);
* a file that reaches ``max_bytes`` is closed and a new one begun (rotation); closed
  files are gzip-compressed (about 4x for these rows) and the oldest deleted so that
  the folder, with room for the file being written, stays under ``keep_bytes``.
  Compression and deletion run in the daemon's state-file thread, never in a tick;
  at start-up they also tidy what a previous run left.

Rows are buffered between flushes, so the log costs the control tick a string
format, not a system call.
"""

from __future__ import annotations

import datetime as dt
import functools
import gzip
import logging
import os
import shutil
from collections.abc import Callable
from concurrent.futures import Executor
from pathlib import Path
from typing import TextIO

from .control.tick import TickRecord

_log = logging.getLogger(__name__)

COLUMNS = (
    "t", "state", "pose_x", "pose_y", "pose_theta", "pose_age_s", "ref_x", "ref_y",
    "ref_theta", "ref_v", "ref_w", "e_d", "e_l", "e_theta", "cross_track_m", "v_cmd", "w_cmd",
    "compute_s", "jitter_s",
)


def _num(value: float | None) -> str:
    return "" if value is None else f"{value:.6g}"


def format_row(record: TickRecord, compute_s: float) -> str:
    """One CSV line (with newline) for a tick."""
    pose, ref, err = record.pose, record.ref, record.error
    fields = [
        f"{record.t:.6f}", record.state,
        *((_num(pose.x), _num(pose.y), _num(pose.theta)) if pose else ("", "", "")),
        _num(record.pose_age_s),
        *((_num(ref.x), _num(ref.y), _num(ref.theta), _num(ref.v), _num(ref.w))
          if ref else ("",) * 5),
        *((_num(err.e_d), _num(err.e_l), _num(err.e_theta)) if err else ("", "", "")),
        _num(record.cross_track_m), _num(record.command.v), _num(record.command.w),
        f"{compute_s:.3e}", f"{record.jitter_s:.3e}",
    ]
    return ",".join(fields) + "\n"


def run_log_path(runs_dir: Path, now_utc: dt.datetime | None = None) -> Path:
    """``runs_dir/run-<UTC timestamp>.csv`` (unique: a counter is added if it exists)."""
    stamp = (now_utc or dt.datetime.now(dt.UTC)).strftime("%Y%m%dT%H%M%SZ")
    path = runs_dir / f"run-{stamp}.csv"
    n = 1
    while path.exists():
        path = runs_dir / f"run-{stamp}-{n}.csv"
        n += 1
    return path


RESTING_STATES = frozenset({"idle", "waiting", "holding"})  # logged at 1 Hz
RESTING_PERIOD_S = 1.0  # one row a second at rest [clock s]
FLUSH_PERIOD_S = 1.0  # a flush at least this often [clock s]
MiB = 1 << 20


class RunLog:
    """Writes tick rows to ``runs_dir``, rotating and pruning as the module docstring says.

    Args:
        runs_dir: the folder (created if needed).
        max_bytes: a file is rotated once it is this large [bytes].
        keep_bytes: the folder, the live file's room included, stays under this [bytes].
        executor: where compression and pruning run (the daemon's file thread);
            None runs them inline (tests, tools).
        now_utc: the clock for file names (default: the system's UTC time).
    """

    def __init__(self, runs_dir: Path, *, max_bytes: int = 16 * MiB,
                 keep_bytes: int = 180 * MiB, executor: Executor | None = None,
                 now_utc: Callable[[], dt.datetime] | None = None) -> None:
        if not 0 < max_bytes < keep_bytes:
            raise ValueError(f"RunLog: need 0 < max_bytes ({max_bytes}) < keep_bytes "
                             f"({keep_bytes})")
        runs_dir.mkdir(parents=True, exist_ok=True)
        self.runs_dir = runs_dir
        self.max_bytes = max_bytes
        self.keep_bytes = keep_bytes
        self._executor = executor
        self._now_utc = now_utc
        self._file: TextIO | None = None
        self.path = self._open_new()
        self._last_flush_t: float | None = None
        self._last_resting_t: float | None = None
        self.rows = 0
        self.rows_skipped = 0
        self.rotations = 0
        self._housekeep()  # what a previous run left: compress, prune

    def _open_new(self) -> Path:
        now = None if self._now_utc is None else self._now_utc()
        path = run_log_path(self.runs_dir, now)
        self._file = path.open("x", encoding="utf-8", newline="")
        self._file.write(",".join(COLUMNS) + "\n")
        self._file.flush()  # the header is on disk before the first tick
        self._bytes = len(COLUMNS) + sum(map(len, COLUMNS))
        return path

    def write(self, record: TickRecord, compute_s: float) -> None:
        """Append one tick (at rest, at most one a second and each state change)."""
        if self._file is None:
            return
        changed = bool(record.transitions)
        if record.state in RESTING_STATES and not changed:
            last = self._last_resting_t
            if last is not None and record.t - last < RESTING_PERIOD_S:
                self.rows_skipped += 1
                return
        if record.state in RESTING_STATES:
            self._last_resting_t = record.t
        row = format_row(record, compute_s)
        self._file.write(row)
        self._bytes += len(row)
        self.rows += 1
        if changed or self._last_flush_t is None or (
                record.t - self._last_flush_t >= FLUSH_PERIOD_S):
            self._file.flush()
            self._last_flush_t = record.t
        if self._bytes >= self.max_bytes:
            self._rotate()

    def _rotate(self) -> None:
        assert self._file is not None
        self._file.close()
        self._file = None
        self.path = self._open_new()
        self.rotations += 1
        self._housekeep()

    def _housekeep(self) -> None:
        live = self.path
        job = functools.partial(tidy_runs, self.runs_dir, live, self.keep_bytes - self.max_bytes)
        if self._executor is None:
            job()
        else:
            self._executor.submit(job)

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def tidy_runs(runs_dir: Path, live: Path, budget_bytes: int) -> None:
    """Compress every closed run log, then delete the oldest until they fit ``budget_bytes``.

    Room is made first: while a closed log is compressed, it and its compressed copy
    (never larger than the log) are both on disk, so the oldest compressed logs are
    deleted beforehand until that peak fits the budget too; the folder never grows
    past it, also in the moment of compression. ``live`` (the file being written) is
    never touched. Errors are logged, not raised: this runs in a worker thread, and a
    failure to tidy must not stop the daemon.
    """
    try:
        pending = [p for p in sorted(runs_dir.glob("run-*.csv")) if p != live]
        if pending:
            sizes = [p.stat().st_size for p in pending]
            _prune(runs_dir, budget_bytes - sum(sizes) - max(sizes), "run-*.csv.gz")
        for path in pending:
            _compress(path)
        _prune(runs_dir, budget_bytes, "run-*.csv*", live)
    except OSError as exc:
        _log.error("event=run_log_tidy_failed folder=%s error=%r", runs_dir, str(exc))


def _prune(runs_dir: Path, budget_bytes: int, pattern: str, live: Path | None = None) -> None:
    """Delete the oldest files matching ``pattern`` (never ``live``) until they fit."""
    closed = sorted((p for p in runs_dir.glob(pattern) if p != live),
                    key=lambda p: (p.stat().st_mtime, p.name))
    total = sum(p.stat().st_size for p in closed)
    for path in closed:
        if total <= budget_bytes:
            break
        total -= path.stat().st_size
        path.unlink()
        _log.info("event=run_log_deleted path=%s", path)


def _compress(path: Path) -> None:
    """``path`` -> ``path.gz`` (written whole, then the original removed)."""
    target = path.with_name(path.name + ".gz")
    tmp = target.with_name(target.name + ".tmp")
    with path.open("rb") as src, gzip.open(tmp, "wb", compresslevel=6) as dst:
        shutil.copyfileobj(src, dst, 1 << 20)
    stat = path.stat()
    os.utime(tmp, (stat.st_atime, stat.st_mtime))  # keeps its place in the age order
    os.replace(tmp, target)
    path.unlink()
