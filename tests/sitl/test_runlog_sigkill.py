"""A run log killed with SIGKILL loses at most the last second of rows.

A real process writes tracking rows with the daemon's RunLog at 50 Hz of real time
and prints each row's time after writing it; the test kills it with SIGKILL and
reads what reached the file.
"""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from .conftest import ROOT

pytestmark = pytest.mark.sitl

WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from neurotrack.geometry import Command, Pose
    from neurotrack.service.control.tick import TickRecord
    from neurotrack.service.runlog import RunLog
    log = RunLog(Path(sys.argv[1]))
    print(log.path, flush=True)
    t0 = time.monotonic()
    for i in range(100_000):
        t = time.monotonic() - t0
        log.write(TickRecord(t, "tracking", Pose(i * 0.01, 0.0, 0.0), 0.01, None, None,
                             None, Command(0.5, 0.0), 1e-4), 1e-5)
        print(f"{t:.6f}", flush=True)
        time.sleep(0.02)
""")


def test_sigkill_loses_at_most_one_second_of_rows(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path / "runs")], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    path = Path(proc.stdout.readline().strip())
    deadline = time.monotonic() + 60.0
    written = 0.0
    while written < 3.5:  # 3.5 s of rows, so several flushes have happened
        assert time.monotonic() < deadline
        written = float(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10.0)
    rest = proc.stdout.read().split()
    proc.stdout.close()
    last_written = float(rest[-1]) if rest else written
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows, "nothing reached the file"
    lost_s = last_written - float(rows[-1]["t"])
    assert lost_s <= 1.0 + 0.05, f"{lost_s:.3f} s of rows lost"
