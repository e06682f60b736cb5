"""deploy/neurotrack.service passes the real systemd-analyze (run offline, as a child process).

`verify` also checks that ExecStart names an executable, so it runs against a throwaway
root that holds systemd's own units plus a stand-in for the installed console script at
the path INSTALL.md installs it to. (The unit's settings are read as text in
tests/unit/test_systemd_unit.py.)
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "deploy" / "neurotrack.service"
SYSTEMD_UNITS = Path("/usr/lib/systemd/system")
MAX_EXPOSURE = 2.0

needs_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed"
)


def _exec_path() -> str:
    match = re.search(r"^ExecStart=(\S+)", UNIT.read_text(), re.MULTILINE)
    assert match, "the unit has no ExecStart"
    return match.group(1)


def _fake_root(tmp_path: Path) -> Path:
    """A root with systemd's units, our unit, and an executable at ExecStart's path."""
    root = tmp_path / "root"
    shutil.copytree(SYSTEMD_UNITS, root / "usr" / "lib" / "systemd" / "system", symlinks=True)
    unit_dir = root / "etc" / "systemd" / "system"
    unit_dir.mkdir(parents=True)
    shutil.copy(UNIT, unit_dir / UNIT.name)
    exe = root / _exec_path().lstrip("/")
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(0o755)
    return root


@needs_analyze
@pytest.mark.skipif(not SYSTEMD_UNITS.is_dir(), reason="no systemd unit directory")
def test_systemd_analyze_verify_accepts_the_unit(tmp_path: Path) -> None:
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", f"--root={_fake_root(tmp_path)}", UNIT.name],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 0, result.stderr
    assert UNIT.name not in result.stderr, result.stderr


@needs_analyze
def test_systemd_analyze_verify_rejects_a_missing_executable(tmp_path: Path) -> None:
    root = _fake_root(tmp_path)
    (root / _exec_path().lstrip("/")).unlink()
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", f"--root={root}", UNIT.name],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode != 0
    assert "not executable" in result.stderr


@needs_analyze
def test_security_exposure_is_at_most_two(tmp_path: Path) -> None:
    result = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", "--no-pager", str(UNIT)],
        capture_output=True, text=True, timeout=60, check=False,
    )
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", result.stdout)
    assert match, f"no exposure level in:\n{result.stdout}\n{result.stderr}"
    exposure = float(match.group(1))
    assert exposure <= MAX_EXPOSURE, result.stdout
