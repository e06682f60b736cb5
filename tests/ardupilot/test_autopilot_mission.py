"""Issue 12 item 1 on the real autopilot: the daemon follows ArduPilot's own mission.

With ``mission.source: autopilot`` (the only edit to the stock config besides the
tier's links and folder), the operator uploads to the autopilot as usual: here
MAVProxy on ArduPilot's SERIAL2, ``wp load`` of a QGC WPL file with a home line, as
MAVProxy users do. The daemon (on SERIAL1) downloads the mission, the operator
engages (GUIDED, arm) from the judge's link, and the verdict comes from ArduPilot's
own reports on that link: GLOBAL_POSITION_INT (where ArduPilot says the rover is)
for the waypoints passed, SIMSTATE for the stop. How soon the daemon notices a
change is observed from outside too, by downloading the daemon's mission from its
ground-station endpoint (``neurotrack mission download``).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from neurotrack.service.mission.files import WaypointFileError, read_waypoint_file

from .conftest import SPEEDUP
from .flights import Rig, daemon_rig, mission_budget_s, wait_for_finish
from .judge import GeoPoint, enu_from_geo, waypoints_passed_in_order
from .missions import ELL, Mission, write_global_wpl
from .procs import ROOT, ArduPilotDist

pytestmark = pytest.mark.timeout(900)

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
EDITS = {"mission.source": "autopilot"}
PASS_M = 0.5  # waypoints passed within this, by ArduPilot's GLOBAL_POSITION_INT
NOTICE_S = 5.0  # the bound on noticing a change while not tracking [real s]
CRUISE_MPS = 0.8  # the stock path.cruise_speed_mps


def _mavproxy_wp_load(rig: Rig, path: Path, folder: Path, timeout_s: float = 60.0) -> float:
    """``wp load`` into the autopilot from MAVProxy on SERIAL2; returns the real time of
    ArduPilot's MISSION_ACK (ACCEPTED) as MAVProxy printed it."""
    if not MAVPROXY.exists():
        pytest.skip("MAVProxy is not installed in this environment")
    log = folder / f"mavproxy-{path.stem}.log"
    cmd = [sys.executable, str(MAVPROXY), "--master", rig.rover.url(2), "--non-interactive",
           "--target-system", "1", "--target-component", "1", "--no-state",
           "--cmd", f"wp load {path}"]
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=folder,
                                stdin=subprocess.DEVNULL,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None:
            if "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in log.read_text(errors="replace"):
                return time.monotonic()
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy's wp load was not accepted:\n{log.read_text()}")
    finally:
        proc.kill()
        proc.wait(timeout=10)


def _daemon_waypoints(rig: Rig, folder: Path, origin: GeoPoint) -> list[tuple[float, float]]:
    """The waypoints the daemon holds (downloaded from its ground-station endpoint), ENU."""
    assert rig.daemon is not None
    out = folder / "daemon-mission.waypoints"
    done = subprocess.run([sys.executable, "-m", "neurotrack", "mission", "download", "-o",
                           str(out), "--to", rig.daemon.gcs_url], cwd=ROOT,
                          capture_output=True, text=True, timeout=60, check=False)
    if done.returncode != 0 or not out.exists():
        return []
    return [enu_from_geo(origin, GeoPoint(it.x, it.y)) for it in read_waypoint_file(out)
            if it.is_waypoint and it.is_global]


def _same_points(got: list[tuple[float, float]], want: tuple[tuple[float, float], ...]) -> bool:
    return len(got) == len(want) and all(
        abs(a[0] - b[0]) < 0.05 and abs(a[1] - b[1]) < 0.05 for a, b in zip(got, want,
                                                                             strict=True))


def _wait_daemon_has(rig: Rig, folder: Path, mission: Mission, since: float) -> float:
    """Real seconds from ``since`` until the daemon holds ``mission``'s waypoints."""
    deadline = since + 30.0
    while time.monotonic() < deadline:
        try:
            held = _daemon_waypoints(rig, folder, rig.origin)
        except WaypointFileError:  # still the empty mission it had: not yet
            held = []
        if _same_points(held, mission.waypoints_enu):
            return time.monotonic() - since
        time.sleep(0.1)
    assert rig.daemon is not None
    raise AssertionError(f"the daemon did not take the autopilot's mission\n"
                         f"{rig.daemon.log_text()[-3000:]}")


def _wait_first_download(rig: Rig) -> None:
    """Until the daemon has downloaded the autopilot's (empty) mission once: what it
    finds at start-up is the stored mission (held, by the restart rules); the
    operator's upload after that is a mission command."""
    assert rig.daemon is not None
    rig.daemon.wait_log(r"event=autopilot_mission items=0 ", "the first download")


def _load(rig: Rig, mission: Mission, folder: Path) -> float:
    path = write_global_wpl(folder / f"{mission.name}.waypoints", rig.origin,
                            mission.geo_points(rig.origin))
    return _mavproxy_wp_load(rig, path, folder)


def test_a_mission_loaded_into_ardupilot_by_mavproxy_is_followed_and_flown(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    with daemon_rig(ardupilot, tmp_path, model="rover", speedup=SPEEDUP, edits=EDITS) as rig:
        _wait_first_download(rig)
        accepted = _load(rig, ELL, tmp_path)
        noticed_s = _wait_daemon_has(rig, tmp_path, ELL, accepted)
        assert noticed_s <= NOTICE_S
        engaged = rig.engage_as_operator()
        obs = rig.observer
        finished = wait_for_finish(obs, ELL.waypoints_enu, after_s=engaged,
                                   sim_s=mission_budget_s(ELL, CRUISE_MPS))
        assert rig.daemon is not None
        log = rig.daemon.log_text()
        assert finished, log[-3000:]
        fused = [s for s in obs.fused_track() if s.t_s >= engaged]
        assert waypoints_passed_in_order(fused, ELL.waypoints_enu, PASS_M) == len(
            ELL.waypoints_enu), log[-3000:]
        worst = max(min(math.hypot(s.x_m - x, s.y_m - y) for s in fused)
                    for x, y in ELL.waypoints_enu)
        print(f"noticed {noticed_s:.2f} s after ArduPilot's ACK; worst waypoint miss "
              f"{worst:.3f} m (GLOBAL_POSITION_INT)")


# ELL with its corner moved 4 m east: the same number of items, so ArduPilot's
# MISSION_CURRENT.total does not change; only a download shows it.
ELL_MOVED = Mission("ell_moved", ((0.0, 0.0), (4.0, 30.0), (10.0, 30.0)))
# While driving ELL's first leg north, the plan changes to turn west at 24 m (the
# old plan's corner is at 30 m).
WEST = Mission("west", ((0.0, 0.0), (0.0, 24.0), (-10.0, 24.0)))


def test_a_change_keeping_the_count_is_noticed_within_5_s_and_a_change_mid_run_taken_over(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    with daemon_rig(ardupilot, tmp_path, model="rover", speedup=SPEEDUP, edits=EDITS) as rig:
        _wait_first_download(rig)
        _wait_daemon_has(rig, tmp_path, ELL, _load(rig, ELL, tmp_path))
        accepted = _load(rig, ELL_MOVED, tmp_path)
        noticed_s = _wait_daemon_has(rig, tmp_path, ELL_MOVED, accepted)
        assert noticed_s <= NOTICE_S
        print(f"same-count change noticed {noticed_s:.2f} s after ArduPilot's ACK")
        engaged = rig.engage_as_operator()
        obs = rig.observer

        def north_of(metres: float) -> bool:
            track = obs.fused_track()
            return bool(track) and track[-1].y_m >= metres

        obs.wait(lambda: north_of(1.0), "moving up the first leg", sim_s=60.0)
        _load(rig, WEST, tmp_path)  # mid-run: the daemon takes the new plan over
        changed_at = obs.t_s  # (ArduPilot's ACK, on its clock)
        assert obs.fused_track()[-1].y_m < 20.0, "the new plan came too late to test"
        finished = wait_for_finish(obs, WEST.waypoints_enu, after_s=changed_at,
                                   sim_s=mission_budget_s(WEST, CRUISE_MPS))
        assert rig.daemon is not None
        log = rig.daemon.log_text()
        assert finished, log[-3000:]
        after = [s for s in obs.fused_track() if s.t_s >= changed_at]
        assert waypoints_passed_in_order(after, WEST.waypoints_enu, PASS_M) == 2, log[-3000:]
        assert max(s.y_m for s in after) < 26.0, "it drove on towards the old plan's corner"
        print(f"new plan at y = {after[0].y_m:.1f} m; furthest north after it "
              f"{max(s.y_m for s in after):.2f} m (new corner 24 m, old 30 m)")
        assert engaged < changed_at
