"""Issue 8 item 7 (its engage part): auto-engage against ArduPilot's real start-up.

ArduPilot starts in INITIALISING, accepts GUIDED then, comes up in MANUAL a second
later and overwrites a GUIDED once more 0.4 s after that (docs/ARDUPILOT.md,
"start-up"); arming is refused for its first 20-40 simulated seconds. A daemon that
is up before the autopilot (the usual order on a rover: the companion boots faster)
sees all of that, and must tell it from a pilot taking over.

Since the restart rules (docs/DAEMON.md, "Engage and restart rules") auto_engage
never engages at the daemon's own start-up; what triggers it while the autopilot
is still starting is a mission upload, which is what this test does.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from . import actions as op
from .conftest import SPEEDUP
from .flights import daemon_rig, wait_for_finish
from .judge import GeoPoint
from .missions import ELL
from .observer import MODE
from .procs import HOME, ArduPilotDist

pytestmark = pytest.mark.timeout(900)
DO_SET_MODE = 176


def test_auto_engage_outlasts_ardupilot_start_up_and_flies_a_mission_uploaded_during_it(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    with daemon_rig(ardupilot, tmp_path, model="rover", speedup=SPEEDUP, auto_engage=True,
                    daemon_first=True) as rig:
        obs, tap, daemon = rig.observer, rig.tap, rig.daemon
        assert tap is not None
        assert daemon is not None
        obs.wait(lambda: bool(tap.heartbeats), "ArduPilot's first heartbeat", sim_s=10.0)
        path = ELL.write_for_daemon(tmp_path / "ell.waypoints", GeoPoint(HOME[0], HOME[1]))
        done = daemon.upload(path)
        assert done.returncode == 0, done.stdout + done.stderr
        obs.wait(lambda: obs.engaged_at("GUIDED") is not None, "auto-engaged", sim_s=120.0)
        assert tap.heartbeats[0].custom_mode == MODE["INITIALISING"], (
            "the daemon's line did not see ArduPilot start (the test did not test the case)")
        starting = [hb.t_s for hb in tap.heartbeats if hb.custom_mode == MODE["INITIALISING"]]
        first_mode_set = next(c.t_s for c in tap.commands if c.command == DO_SET_MODE)
        assert first_mode_set > starting[-1] + 1.0, "a mode set during start-up is undone"
        engaged = obs.engaged_at("GUIDED")
        assert engaged is not None
        op.wait_ready(obs)  # the judge's frame: the EKF origin
        assert wait_for_finish(obs, ELL.waypoints_enu, after_s=engaged, sim_s=200.0), (
            daemon.log_text()[-3000:])
