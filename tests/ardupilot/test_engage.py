"""Issue 8 item 7 (its engage part): auto-engage against ArduPilot's real start-up.

ArduPilot starts in INITIALISING, accepts GUIDED then, and comes up in MANUAL a
second later (docs/ARDUPILOT.md, "boot"); arming is refused for its first 20-40
simulated seconds. A daemon that is up before the autopilot (the usual order on
a rover: the companion boots faster) sees all of that, and must tell it from a
pilot taking over.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from . import actions as op
from .conftest import SPEEDUP
from .flights import daemon_rig, wait_for_finish
from .missions import ELL
from .observer import MODE
from .procs import ArduPilotDist

pytestmark = pytest.mark.timeout(900)


def test_auto_engage_at_boot_outlasts_ardupilot_start_up_and_flies_the_stored_mission(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    daemon_dir = tmp_path / "daemon"
    with daemon_rig(ardupilot, tmp_path / "first", model="rover", speedup=SPEEDUP,
                    daemon_dir=daemon_dir) as rig:
        rig.upload(ELL)  # stored in the daemon's state folder
    with daemon_rig(ardupilot, tmp_path / "boot", model="rover", speedup=SPEEDUP,
                    auto_engage=True, daemon_first=True, daemon_dir=daemon_dir) as rig:
        obs, tap = rig.observer, rig.tap
        assert tap is not None
        assert rig.daemon is not None
        obs.wait(lambda: obs.engaged_at("GUIDED") is not None, "auto-engaged", sim_s=120.0)
        assert any(hb.custom_mode == MODE["INITIALISING"] for hb in tap.heartbeats), (
            "the daemon's line did not see ArduPilot start (the test did not test the case)")
        engaged = obs.engaged_at("GUIDED")
        assert engaged is not None
        op.wait_ready(obs)  # the judge's frame: the EKF origin
        assert wait_for_finish(obs, ELL.waypoints_enu, after_s=engaged, sim_s=200.0), (
            rig.daemon.log_text()[-3000:])
