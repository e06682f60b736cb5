"""``neurotrack plot`` with a mission file, as a user runs it: a table and a PNG."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.sitl

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def plot(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "neurotrack", "plot", *args],
                          capture_output=True, text=True, timeout=120, check=False)


def test_plot_of_a_mission_file_prints_the_path_and_draws_it(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "preview.png"
    proc = plot(str(EXAMPLES / "square_local.waypoints"), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = proc.stdout.splitlines()
    # Item 0 is the rover's start (home): reached, not driven to (the preview says so).
    assert "4 waypoints from (0.00, 0.00)" in lines[0]
    assert "item 0 under the rover at the start: reached, not driven to" in lines[1]
    assert lines[-1] == f"wrote {out}"


def test_plot_refuses_logs_and_missions_together(tmp_path: Path) -> None:
    log = tmp_path / "truth.csv"
    log.write_text("t,x,y,theta,v,w,v_cmd,w_cmd,mode,armed\n0,0,0,0,0,0,0,0,GUIDED,1\n")
    proc = plot(str(log), str(EXAMPLES / "square_local.yaml"))
    assert proc.returncode == 2
    assert "either logs or mission files, not both" in proc.stderr
