"""``neurotrack paper`` in a real process without matplotlib: what works, and what it asks for."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

_NO_MATPLOTLIB = """
import sys
sys.modules["matplotlib"] = None  # import matplotlib now raises ImportError
from neurotrack.sim.paper import main
sys.exit(main("paper", sys.argv[1:]))
"""


@pytest.mark.parametrize(("args", "status"), [(["--no-figures"], 0), ([], 3)])
def test_without_matplotlib_no_figures_works_and_figures_say_what_to_install(
    tmp_path: Path, args: list[str], status: int
) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", _NO_MATPLOTLIB, "--out", str(tmp_path / "figs"), *args],
        capture_output=True, text=True, timeout=100, check=False,
    )
    assert proc.returncode == status, proc.stderr
    assert "circle_backstepping" in proc.stdout
    if status:
        assert "pip install neurotrack[plot]" in proc.stderr
    assert not (tmp_path / "figs").exists() or not any((tmp_path / "figs").iterdir())
