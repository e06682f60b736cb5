"""Read the project's two CSV logs: the simulator's ground truth and the daemon's run log.

Both formats are pinned in docs/ARCHITECTURE.md; a file is told apart by its header
row alone. Numeric columns become float arrays (an empty field, which the run log
writes where there is no pose or no reference, becomes NaN); the text columns
(`mode` of the ground truth, `state` of the run log) stay strings. Extra columns
are kept, so a newer writer does not break an older reader.

Anything else (another CSV, a truncated row, a word where a number belongs) is a
:class:`LogFormatError` that names the file, the line, the column and the value.
"""

from __future__ import annotations

import csv
import gzip
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
LogKind = Literal["groundtruth", "runlog"]

GROUNDTRUTH_COLUMNS = ("t", "x", "y", "theta", "v", "w", "v_cmd", "w_cmd", "mode", "armed")
RUNLOG_COLUMNS = (
    "t", "state", "pose_x", "pose_y", "pose_theta", "pose_age_s", "ref_x", "ref_y",
    "ref_theta", "ref_v", "ref_w", "e_d", "e_l", "e_theta", "cross_track_m", "v_cmd",
    "w_cmd", "compute_s", "jitter_s",
)
_TEXT_COLUMNS = {"groundtruth": ("mode",), "runlog": ("state",)}
_DESCRIPTION = {"groundtruth": "simulator ground-truth log", "runlog": "daemon run log"}


class LogFormatError(ValueError):
    """A file is not a readable neurotrack log; the message says where and why."""


@dataclass(frozen=True)
class LogTable:
    """One log file, column by column.

    Attributes:
        kind: "groundtruth" (``neurotrack sim --log``) or "runlog" (the daemon's).
        path: the file it was read from.
        numbers: numeric columns by name, one float per row (NaN where empty).
        texts: text columns by name, one string per row.
    """

    kind: LogKind
    path: Path
    numbers: dict[str, FloatArray]
    texts: dict[str, tuple[str, ...]]

    @property
    def rows(self) -> int:
        """Number of data rows."""
        return len(self.numbers["t"])

    @property
    def description(self) -> str:
        """What the file is, in words ("daemon run log", ...)."""
        return _DESCRIPTION[self.kind]

    def col(self, name: str) -> FloatArray:
        """A numeric column by name (KeyError naming the known columns if absent)."""
        try:
            return self.numbers[name]
        except KeyError:
            known = ", ".join(sorted(self.numbers))
            raise KeyError(f"{self.path}: no numeric column {name!r} (have {known})") from None


def detect_kind(header: Sequence[str]) -> LogKind | None:
    """Which log a header row belongs to, or None if it is neither."""
    names = {name.strip() for name in header}
    if set(RUNLOG_COLUMNS) <= names:
        return "runlog"
    if set(GROUNDTRUTH_COLUMNS) <= names:
        return "groundtruth"
    return None


def read_log(path: Path) -> LogTable:
    """Read a ground-truth or run log (``.csv``, or ``.csv.gz`` as the daemon compresses
    its older run logs).

    Raises:
        LogFormatError: the file is missing, empty, has an unknown header, or a bad row.
    """
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", newline="") as handle:
                return _parse(path, csv.reader(handle))
        with path.open(newline="") as handle:
            return _parse(path, csv.reader(handle))
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{path}: cannot read: {exc}") from exc
    except csv.Error as exc:
        raise LogFormatError(f"{path}: not a CSV file: {exc}") from exc


def _parse(path: Path, reader: Iterator[list[str]]) -> LogTable:
    header = next(reader, None)
    if header is None:
        raise LogFormatError(f"{path}: empty file, expected a header row")
    header = [name.strip() for name in header]
    kind = detect_kind(header)
    if kind is None:
        raise LogFormatError(
            f"{path}: line 1: header {','.join(header)[:120]!r} is neither a daemon run log "
            f"({','.join(RUNLOG_COLUMNS[:4])},...) nor a simulator ground-truth log "
            f"({','.join(GROUNDTRUTH_COLUMNS[:4])},...)"
        )
    text_names = _TEXT_COLUMNS[kind]
    numbers: dict[str, list[float]] = {n: [] for n in header if n not in text_names}
    texts: dict[str, list[str]] = {n: [] for n in header if n in text_names}
    for line_no, row in enumerate(reader, start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise LogFormatError(
                f"{path}: line {line_no}: {len(row)} fields, header has {len(header)}"
            )
        for name, field in zip(header, row, strict=True):
            if name in texts:
                texts[name].append(field)
            else:
                numbers[name].append(_number(path, line_no, name, field))
    return LogTable(
        kind=kind,
        path=path,
        numbers={n: np.asarray(v, dtype=np.float64) for n, v in numbers.items()},
        texts={n: tuple(v) for n, v in texts.items()},
    )


def _number(path: Path, line_no: int, name: str, field: str) -> float:
    text = field.strip()
    if not text:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise LogFormatError(
            f"{path}: line {line_no}: column {name!r}: {field!r} is not a number"
        ) from None
