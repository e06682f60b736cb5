"""The run log: what it writes, when it reaches the disk, and how much of it is kept.

Ticks are made by hand (TickRecord) on a made-up clock; the files are real, in a
temporary folder, and read back with a second handle (what a reader would see
after a crash) or with gzip.
"""

from __future__ import annotations

import csv
import datetime as dt
import gzip
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from neurotrack.service.control.safety import State, Transition
from neurotrack.service.control.tick import TickRecord
from neurotrack.service.runlog import COLUMNS, RunLog, tidy_runs

from neurotrack.geometry import Command, Pose

RATE_HZ = 50.0


def _tick(t: float, state: str = "tracking", changed: bool = False) -> TickRecord:
    moving = state in ("tracking", "stopping")
    transitions = (Transition(State.IDLE, State.TRACKING, "x", t),) if changed else ()
    return TickRecord(t, state, Pose(1.0, 2.0, 0.5), 0.01, None, None, None,
                      Command(0.5 if moving else 0.0, 0.1 if moving else 0.0), 1e-4,
                      transitions=transitions)


def _rows_on_disk(path: Path) -> list[dict[str, str]]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", newline="") as f:  # type: ignore[operator]
        return list(csv.DictReader(f))


def _clock() -> Iterator[dt.datetime]:
    t = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
    while True:
        yield t
        t += dt.timedelta(seconds=1)


def _names() -> object:
    clock = _clock()
    return lambda: next(clock)


def test_the_header_is_on_disk_before_the_first_tick(tmp_path: Path) -> None:
    log = RunLog(tmp_path)
    assert log.path.read_text() == ",".join(COLUMNS) + "\n"
    log.close()


def test_at_rest_one_row_a_second_and_every_state_change(tmp_path: Path) -> None:
    log = RunLog(tmp_path)
    for i in range(500):  # 10 s idle at 50 Hz, a change at 5.0 s
        log.write(_tick(i / RATE_HZ, "idle", changed=(i == 250)), 1e-5)
    log.close()
    times = [float(r["t"]) for r in _rows_on_disk(log.path)]
    assert times == [float(s) for s in range(10)]  # the change at 5.0 s is one of them
    assert log.rows_skipped == 490
    log = RunLog(tmp_path)
    for i in range(100):  # a change at 0.5 s, between two whole seconds: logged too
        log.write(_tick(i / RATE_HZ, "holding", changed=(i == 25)), 1e-5)
    log.close()
    assert [float(r["t"]) for r in _rows_on_disk(log.path)] == [0.0, 0.5, 1.5]


def test_every_tick_is_written_while_the_rover_is_commanded(tmp_path: Path) -> None:
    log = RunLog(tmp_path)
    for i in range(100):
        log.write(_tick(i / RATE_HZ, "tracking" if i < 50 else "stopping"), 1e-5)
    log.close()
    assert len(_rows_on_disk(log.path)) == 100


def test_rows_reach_the_disk_within_a_second_and_at_once_on_a_state_change(
        tmp_path: Path) -> None:
    log = RunLog(tmp_path)
    log.write(_tick(0.0), 1e-5)  # the first row is flushed
    for i in range(1, 50):
        log.write(_tick(i / RATE_HZ), 1e-5)
    on_disk = len(_rows_on_disk(log.path))
    log.write(_tick(1.0), 1e-5)  # a second after the last flush
    assert len(_rows_on_disk(log.path)) == 51 > on_disk
    log.write(_tick(1.02), 1e-5)
    log.write(_tick(1.04, changed=True), 1e-5)
    assert len(_rows_on_disk(log.path)) == 53
    log.close()


def test_a_full_file_is_rotated_and_the_closed_one_compressed_whole(tmp_path: Path) -> None:
    log = RunLog(tmp_path, max_bytes=20_000, keep_bytes=1_000_000, now_utc=_names())
    for i in range(1200):
        log.write(_tick(i / RATE_HZ), 1e-5)
    log.close()
    assert log.rotations >= 3
    compressed = sorted(tmp_path.glob("run-*.csv.gz"))
    assert len(compressed) == log.rotations
    assert sorted(tmp_path.glob("run-*.csv")) == [log.path]
    rows = [r for p in compressed for r in _rows_on_disk(p)] + _rows_on_disk(log.path)
    assert [float(r["t"]) for r in rows] == [i / RATE_HZ for i in range(1200)]
    assert all(os.path.getsize(p) < 20_000 / 2 for p in compressed)  # about 4x smaller


def test_the_oldest_logs_are_deleted_to_stay_under_the_cap(tmp_path: Path) -> None:
    log = RunLog(tmp_path, max_bytes=20_000, keep_bytes=40_000, now_utc=_names())
    for i in range(10_000):  # 200 s of tracking: about 700 kB of rows
        log.write(_tick(i / RATE_HZ), 1e-5)
        if i % 100 == 0:
            total = sum(p.stat().st_size for p in tmp_path.glob("run-*"))
            assert total <= 40_000, "runs/ grew past its cap"
    log.close()
    kept = sorted(tmp_path.glob("run-*.csv.gz"))
    assert kept, "the newest closed logs are kept"
    newest = _rows_on_disk(kept[-1])
    assert float(newest[-1]["t"]) > 190.0


def test_start_up_compresses_and_prunes_what_a_previous_run_left(tmp_path: Path) -> None:
    for n in range(6):
        old = tmp_path / f"run-2025010{n}T000000Z.csv"
        old.write_text(",".join(COLUMNS) + "\n" + ("0,idle" + ",0" * 17 + "\n") * 400)
        os.utime(old, (1_000_000 + n, 1_000_000 + n))
    log = RunLog(tmp_path, max_bytes=10_000, keep_bytes=12_000)
    log.close()
    left = sorted(p.name for p in tmp_path.glob("run-2025*"))
    assert left
    assert all(name.endswith(".csv.gz") for name in left)
    assert "run-20250105T000000Z.csv.gz" in left  # the newest survive
    assert sum(p.stat().st_size for p in tmp_path.glob("run-2025*")) <= 2_000


def test_tidying_never_touches_the_live_file(tmp_path: Path) -> None:
    live = tmp_path / "run-live.csv"
    live.write_text("x" * 50_000)
    tidy_runs(tmp_path, live, budget_bytes=0)
    assert live.read_text() == "x" * 50_000


def test_max_must_be_below_keep() -> None:
    with pytest.raises(ValueError, match="max_bytes"):
        RunLog(Path("/nonexistent"), max_bytes=10, keep_bytes=10)


def test_room_is_made_before_compressing_so_the_folder_never_passes_its_budget(
        tmp_path: Path) -> None:
    # While a closed log is compressed, it and its .gz are both on disk: the oldest
    # compressed logs go first, so that peak fits the budget as well.
    for n in range(10):
        old = tmp_path / f"run-2025010{n}T000000Z.csv.gz"
        old.write_bytes(os.urandom(9_000))
        os.utime(old, (1_000_000 + n, 1_000_000 + n))
    closed = tmp_path / "run-20250201T000000Z.csv"
    closed.write_text(",".join(COLUMNS) + "\n" + ("0,idle" + ",0" * 17 + "\n") * 500)
    size = closed.stat().st_size
    live = tmp_path / "run-20250202T000000Z.csv"
    live.write_text("")
    tidy_runs(tmp_path, live, budget_bytes=100_000)
    survivors = sorted(tmp_path.glob("run-202501*.csv.gz"))
    assert sum(p.stat().st_size for p in survivors) + 2 * size <= 100_000
    assert survivors[-1].name == "run-20250109T000000Z.csv.gz"  # the newest stay
    assert (tmp_path / "run-20250201T000000Z.csv.gz").exists()
