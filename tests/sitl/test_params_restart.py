"""SITL: a parameter set from a ground station outlives a daemon restart; a bad file stops it.

The real daemon as a process, its ground-station endpoint on loopback UDP, a
pymavlink ground station at 255/190. No vehicle is needed: the ground-station
endpoint is served while the daemon waits for its autopilot.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .test_upload_roundtrip import DaemonRig

pytestmark = pytest.mark.sitl


def _param(rig: DaemonRig, send: Any, name: str, timeout_s: float = 15.0) -> float:
    """Ask the daemon (1/191) and return the value it reports for ``name``."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(rig.to, source_system=255, source_component=190)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            send(conn)
            msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if msg is not None and msg.param_id == name:
                return float(msg.param_value)
        raise AssertionError(f"no PARAM_VALUE {name} from the daemon\n{rig.logs()}")
    finally:
        conn.close()


def _read(rig: DaemonRig, name: str) -> float:
    return _param(rig, lambda c: c.mav.param_request_read_send(1, 191, name.encode(), -1), name)


def _set(rig: DaemonRig, name: str, value: float) -> float:
    return _param(rig, lambda c: c.mav.param_set_send(1, 191, name.encode(), value, 9), name)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[DaemonRig]:
    daemon = DaemonRig(tmp_path, with_sim=False)
    try:
        yield daemon
    finally:
        daemon.stop()


def test_a_value_set_from_a_ground_station_is_in_force_after_a_restart(rig: DaemonRig) -> None:
    rig.start()
    assert _read(rig, "PATH_CRUISE") == pytest.approx(0.8)
    assert _set(rig, "PATH_CRUISE", 0.55) == pytest.approx(0.55)
    deadline = time.monotonic() + 10.0
    while not (rig.state_dir / "params.json").exists():  # written within a second
        assert time.monotonic() < deadline, rig.logs()
        time.sleep(0.05)
    rig.stop()
    rig.procs.clear()
    rig.start()
    assert _read(rig, "PATH_CRUISE") == pytest.approx(0.55)


def test_an_unusable_parameter_file_stops_start_up_naming_it(rig: DaemonRig) -> None:
    rig.state_dir.mkdir(parents=True)
    path = rig.state_dir / "params.json"
    path.write_text('{"format": 1, "values": {"limits.max_speed_mps": 99}}')
    done = subprocess.run([sys.executable, "-m", "neurotrack", "run", "--link",
                           f"udpin:127.0.0.1:{rig.ap_port}", "--gcs", "none", "--state-dir",
                           str(rig.state_dir)], capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 2, done.stderr
    assert str(path) in done.stderr
    assert "limits.max_speed_mps: must be <= 20 m/s, got 99" in done.stderr
