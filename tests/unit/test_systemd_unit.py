"""deploy/neurotrack.service is a hardened unit that grants what the daemon needs, read as text.

The real systemd-analyze checks (verify, security) run as child processes in
tests/sitl/test_systemd_analyze.py.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "deploy" / "neurotrack.service"
INSTALL = ROOT / "deploy" / "INSTALL.md"


def _settings() -> dict[str, list[str]]:
    """Key -> every value it is given in the unit (comments and sections dropped)."""
    settings: dict[str, list[str]] = {}
    for raw in UNIT.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        key, _, value = line.partition("=")
        settings.setdefault(key.strip(), []).append(value.strip())
    return settings


def _one(key: str) -> str:
    values = _settings().get(key, [])
    assert len(values) == 1, f"{key}= should be set exactly once, found {values}"
    return values[0]


def _exec_path() -> str:
    return _one("ExecStart").split()[0]


def test_unit_is_a_notify_service_with_a_watchdog_and_restart_on_failure() -> None:
    assert _one("Type") == "notify"
    assert _one("NotifyAccess") == "main"
    assert _one("Restart") == "on-failure"
    watchdog = _one("WatchdogSec")
    match = re.fullmatch(r"(\d+(?:\.\d+)?)s?", watchdog)
    assert match, f"WatchdogSec={watchdog} is not a plain number of seconds"
    assert 0.5 <= float(match.group(1)) <= 10.0


def test_unit_runs_as_an_unprivileged_user_with_serial_access() -> None:
    assert _one("User") not in {"root", "0", ""}
    assert "dialout" in _one("SupplementaryGroups").split()
    assert _one("CapabilityBoundingSet") == ""
    assert _one("NoNewPrivileges") == "yes"


def test_unit_allows_the_sockets_and_devices_the_daemon_uses() -> None:
    families = _one("RestrictAddressFamilies").split()
    assert {"AF_UNIX", "AF_INET", "AF_INET6", "AF_CAN"} <= set(families)
    allowed = {value.split()[0] for value in _settings()["DeviceAllow"]}
    assert {"char-ttyACM", "char-ttyUSB"} <= allowed
    assert _one("DevicePolicy") == "closed"
    # A private network namespace would cut the daemon off from its UDP and CAN links.
    assert _settings().get("PrivateNetwork", ["no"]) == ["no"]
    assert _settings().get("PrivateDevices", ["no"]) == ["no"]


def test_unit_uses_the_state_and_config_paths_the_install_guide_sets_up() -> None:
    exec_start = _one("ExecStart").split()
    assert exec_start[1] == "run"
    assert exec_start[exec_start.index("--config") + 1] == "/etc/neurotrack/neurotrack.yaml"
    # The state directory has one home, StateDirectory=: systemd creates
    # /var/lib/neurotrack and passes it as $STATE_DIRECTORY, the daemon's default.
    assert "--state-dir" not in exec_start
    assert _one("StateDirectory") == "neurotrack"
    assert _one("ConfigurationDirectory") == "neurotrack"
    guide = INSTALL.read_text()
    assert _exec_path() in guide, "INSTALL.md must install the console script ExecStart runs"
    assert "/etc/neurotrack/neurotrack.yaml" in guide
    assert "/var/lib/neurotrack" in guide


def test_unit_documentation_is_a_file_the_package_installs_under_the_venv_it_runs() -> None:
    """Documentation= names a doc that a wheel install puts there (pyproject data-files).

    A wheel installs its data files under the environment's prefix: the venv whose
    console script ExecStart runs (/opt/neurotrack/src exists only for a checkout)."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    data_files: dict[str, list[str]] = setuptools["data-files"]
    prefix = Path(_exec_path()).parents[1]  # /opt/neurotrack/venv/bin/neurotrack -> venv
    docs = _one("Documentation").split()
    assert docs
    for uri in docs:
        assert uri.startswith("file:/"), uri
        installed = Path(uri.removeprefix("file:"))
        relative = installed.relative_to(prefix)  # raises if outside the venv
        sources = [ROOT / p for p in data_files.get(str(relative.parent), [])
                   if Path(p).name == relative.name]
        assert sources, f"{uri}: no data-files entry installs {relative}"
        assert all(src.is_file() for src in sources), sources
