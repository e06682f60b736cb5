"""The wheel path of deploy/INSTALL.md, as a rover without a checkout gets it.

Build the wheel, install it into a fresh virtual environment, leave the source tree,
and run what INSTALL.md tells an operator to run: the version, the config template
and its check, the systemd unit, and the end-to-end demo. Bounded: every step has a
timeout, and the whole test takes a minute or two (most of it pip installing numpy,
pymavlink and friends into the new venv).
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str | Path, cwd: Path, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "VIRTUAL_ENV"}}
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout_s, check=False)
    assert proc.returncode == 0, f"{args}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``bin`` folder of a fresh venv with the wheel installed (no extras)."""
    work = tmp_path_factory.mktemp("wheel")
    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", work / "dist", ROOT,
        cwd=work)
    wheels = list((work / "dist").glob("neurotrack-*.whl"))
    assert len(wheels) == 1, wheels
    run(sys.executable, "-m", "venv", work / "venv", cwd=work)
    run(work / "venv" / "bin" / "python", "-m", "pip", "install", "-q", wheels[0], cwd=work,
        timeout_s=600.0)
    return work / "venv" / "bin"


def test_the_wheel_carries_the_config_template_the_unit_the_dbc_and_the_license(
        installed: Path) -> None:
    wheel = next((installed.parents[1] / "dist").glob("neurotrack-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for inside in ("neurotrack/service/data/neurotrack.yaml",
                   "neurotrack/service/data/neurotrack.service", "neurotrack/data/rover.dbc"):
        assert inside in names
    assert any(n.endswith("LICENSE") and ".dist-info/" in n for n in names)


def test_the_units_documentation_is_installed_where_the_unit_points(installed: Path) -> None:
    """Documentation=file:/opt/neurotrack/venv/share/doc/... is, in this venv, its share/doc."""
    unit = (ROOT / "deploy" / "neurotrack.service").read_text()
    uri = next(line.split("=", 1)[1] for line in unit.splitlines()
               if line.startswith("Documentation="))
    inside_venv = Path(uri.removeprefix("file:")).relative_to("/opt/neurotrack/venv")
    doc = installed.parent / inside_venv
    assert doc.read_text() == (ROOT / "deploy" / "INSTALL.md").read_text()


def test_from_the_wheel_the_config_commands_work_without_a_checkout(
        installed: Path, tmp_path: Path) -> None:
    nt = installed / "neurotrack"
    assert run(nt, "--version", cwd=tmp_path).stdout.startswith("neurotrack ")
    template = run(nt, "config", "--defaults", cwd=tmp_path).stdout
    assert template == (ROOT / "deploy" / "neurotrack.yaml").read_text()
    (tmp_path / "neurotrack.yaml").write_text(template)
    checked = run(nt, "config", "check", "neurotrack.yaml", cwd=tmp_path).stdout
    assert checked.startswith("neurotrack.yaml: ok (")
    unit = run(nt, "config", "--systemd-unit", cwd=tmp_path).stdout
    assert unit == (ROOT / "deploy" / "neurotrack.service").read_text()
    # can.dbc_path: null is the DBC inside the package, in a venv as in a checkout
    (tmp_path / "can.yaml").write_text("link:\n  url: can:virtual:ch0\ncan:\n  dbc_path: null\n")
    assert "can.yaml: ok (link can:virtual:ch0" in run(nt, "config", "check", "can.yaml",
                                                       cwd=tmp_path).stdout


def test_from_the_wheel_the_demo_drives_its_mission(installed: Path, tmp_path: Path) -> None:
    proc = run(installed / "neurotrack", "demo", "--no-plot", "--out", tmp_path / "demo",
               cwd=tmp_path, timeout_s=300.0)
    assert "PASS: all 8 waypoints passed" in proc.stdout
