"""The real `python -m neurotrack run` process refuses a bad config with exit status 2."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_real_process_exits_2_on_a_bad_config(tmp_path: Path) -> None:
    path = tmp_path / "neurotrack.yaml"
    path.write_text("loop:\n  rate_hz: -3\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "neurotrack", "run", "--config", str(path)],
                          capture_output=True, text=True, timeout=60, env=env, check=False)
    assert proc.returncode == 2
    assert "loop.rate_hz: must be >= 10 Hz, got -3" in proc.stderr
