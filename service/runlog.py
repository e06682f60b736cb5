"""The run log: one CSV row per control tick, for plotting and post-mortems.

Columns are pinned in docs/ARCHITECTURE.md (SI units, ENU; empty where there is
no pose or no reference)::

    t,state,pose_x,pose_y,pose_theta,pose_age_s,ref_x,ref_y,ref_theta,ref_v,ref_w,
    e_d,e_l,e_theta,cross_track_m,v_cmd,w_cmd,compute_s,jitter_s

``compute_s`` is the control work of the tick (safety, reference, tracker, final
guard), not the setpoint's send system call; ``jitter_s`` is the tick's start
minus its deadline.

Rows are buffered and flushed about once a second (and on close), so the log
costs the control tick a string format, not a system call.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import TextIO

from .control.tick import TickRecord

COLUMNS = (
    "t", "state", "pose_x", "pose_y", "pose_theta", "pose_age_s", "ref_x", "ref_y",
    "ref_theta", "ref_v", "ref_w", "e_d", "e_l", "e_theta", "cross_track_m", "v_cmd", "w_cmd",
    "compute_s", "jitter_s",
)
_FLUSH_EVERY_ROWS = 64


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


class RunLog:
    """Appends tick rows to a CSV file.

    Args:
        path: the file to create (its folder is created too).
    """

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: TextIO | None = path.open("x", encoding="utf-8", newline="")
        self._file.write(",".join(COLUMNS) + "\n")
        self._pending = 0
        self.rows = 0

    def write(self, record: TickRecord, compute_s: float) -> None:
        """Append one tick."""
        if self._file is None:
            return
        self._file.write(format_row(record, compute_s))
        self.rows += 1
        self._pending += 1
        if self._pending >= _FLUSH_EVERY_ROWS:
            self._file.flush()
            self._pending = 0

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None
