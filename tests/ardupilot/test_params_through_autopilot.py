"""Issue 12 item 4 on the real autopilot: a ground station on ArduPilot tunes the daemon.

An operator's ground station is connected to the autopilot (a telemetry radio on a
SERIAL port), not to the companion computer. ArduPilot routes MAVLink between its
ports, so the daemon's component 1/191 on SERIAL1 is reachable from a ground station
on SERIAL2 with no second link: MAVProxy there, ``--target-component 191``, lists the
daemon's parameters, sets one (validated, applied, stored in the daemon's state
directory) and has a bad one refused with the old value kept. This is the
``param show`` / ``param set`` of tests/sitl/test_mavproxy_interop.py, through the
real ArduPilot's router instead of the daemon's own ground-station endpoint; then
``neurotrack status`` on that port shows the daemon's state and its reason.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.parameters import ParamTable

from ..sitl.test_mavproxy_interop import MAVPROXY, MavproxySession
from .conftest import SPEEDUP
from .flights import daemon_rig
from .procs import ROOT, ArduPilotDist

pytestmark = pytest.mark.timeout(600)

# What the daemon lists with the stock config: limits, path settings, the neural gains.
PARAMS = len(ParamTable(load_config(None)).params)


def _saved(state_dir: Path) -> dict[str, object]:
    path = state_dir / "params.json"
    values: dict[str, object] = json.loads(path.read_text())["values"] if path.exists() else {}
    return values


def test_mavproxy_on_the_autopilot_shows_and_sets_the_daemons_parameters(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    if not MAVPROXY.exists():
        pytest.skip("MAVProxy is not installed in this environment")
    with daemon_rig(ardupilot, tmp_path, model="rover", speedup=SPEEDUP) as rig:
        assert rig.daemon is not None
        session = MavproxySession(rig.rover.url(2), tmp_path)
        try:
            session.wait(r"Detected vehicle 1:191", timeout_s=60.0)
            received = session.wait(r"Received \d+ parameters", timeout_s=60.0)
            assert int(received.split()[1]) == PARAMS, session.text()
            shown = session.command("param show PATH_CRUISE", r"PATH_CRUISE\s+\S+").split()[1]
            assert float(shown) == pytest.approx(0.8, rel=1e-6)  # the stock config's
            session.command("param set PATH_CRUISE 0.6", r"PATH_CRUISE = 0\.6 m/s, applies now")
            deadline = time.monotonic() + 10.0
            while _saved(rig.daemon.state_dir).get("path.cruise_speed_mps") != 0.6:
                assert time.monotonic() < deadline, _saved(rig.daemon.state_dir)
                time.sleep(0.1)
            refused = session.command("param set LIM_SPEED 25", r"refused LIM_SPEED = 25: .*")
            assert "limits.max_speed_mps: must be <= 20 m/s, got 25" in refused
            session.wait(r"Failed to set LIM_SPEED to 25")
            shown = session.command("param show LIM_SPEED", r"LIM_SPEED\s+\S+").split()[1]
            assert float(shown) == pytest.approx(1.0, rel=1e-6)  # the old value, kept
        finally:
            session.close()
        assert _saved(rig.daemon.state_dir) == {"path.cruise_speed_mps": 0.6}
        assert "event=param_set name=PATH_CRUISE value=0.6" in rig.daemon.log_text()
        # neurotrack status on the same autopilot port hears the daemon the same way.
        done = subprocess.run([sys.executable, "-m", "neurotrack", "status", "--json",
                               "--to", rig.rover.url(2), "--timeout-s", "30"], cwd=ROOT,
                              capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 0, done.stderr
        status = json.loads(done.stdout)
        assert status["state"] == "idle"
        assert status["reason"]  # why it is idle, asked for and answered through ArduPilot
        assert status["mode"] is not None
        assert status["vehicle_stale"] is False
