"""``neurotrack tune`` end to end as a process: a tiny sweep, its table, snippet, JSON, plot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_a_tiny_sweep_prints_the_table_and_a_snippet_and_writes_json_and_the_plot(
    tmp_path: Path,
) -> None:
    pytest.importorskip("matplotlib")
    plot, out = tmp_path / "tradeoff.png", tmp_path / "sets.json"
    proc = subprocess.run(
        [sys.executable, "-m", "neurotrack", "tune", "--kinds", "neural,neural_bounded",
         "--missions", "line", "--samples", "3", "--rounds", "2", "--starts", "2",
         "--rate", "25", "--pose-rate", "10", "--pose-noise-m", "0.01",
         "--plot", str(plot), "--json", str(out)],
        capture_output=True, text=True, timeout=110, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| neural | " in proc.stdout
    assert "| neural_bounded | " in proc.stdout
    assert "controller:\n  type: neural" in proc.stdout
    assert "tune: neural round 2/2" in proc.stderr
    assert "100.0 %" in proc.stderr
    records = json.loads(out.read_text())
    assert len(records) == 2 * 2 * 3  # kinds x rounds x samples
    assert sum(r["best"] for r in records) == 2
    assert plot.read_bytes().startswith(PNG_MAGIC)
