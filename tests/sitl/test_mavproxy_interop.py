"""A real third-party client: MAVProxy loads missions into the running daemon.

MAVProxy runs headless (``--non-interactive``) aimed at the daemon's mission
server (target 1/191); its commands are given with ``--cmd`` (a non-interactive
MAVProxy does not read stdin). ``wp load`` uploads a QGC WPL file with
MISSION_ITEM_INT, local x/y scaled by 1e7 as MAVProxy does, and our
``mission download`` must return the same items. The other way round, MAVProxy's
``wp save`` downloads what our CLI uploaded and writes it as a QGC WPL file.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from neurotrack.service.mission.files import read_waypoint_file

from .test_upload_roundtrip import EXAMPLES, DaemonRig

pytestmark = pytest.mark.sitl

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonRig]:
    if not MAVPROXY.exists():
        pytest.skip("MAVProxy is not installed in this environment")
    daemon = DaemonRig(tmp_path_factory.mktemp("daemon"))
    try:
        daemon.start()
        daemon.wait_for_origin()
        yield daemon
    finally:
        daemon.stop()


def run_mavproxy(rig: DaemonRig, folder: Path, command: str, done_text: str,
                 timeout_s: float = 30.0) -> str:
    """Run MAVProxy with one command until ``done_text`` appears in its output (bounded)."""
    log = folder / "mavproxy.log"
    cmd = [sys.executable, str(MAVPROXY), "--master", rig.to, "--non-interactive",
           "--target-system", "1", "--target-component", "191", "--no-state",
           "--cmd", command]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # so its output can be watched as it comes
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=folder,
                                stdin=subprocess.DEVNULL, env=env)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None:
            if done_text in log.read_text(errors="replace"):
                return log.read_text(errors="replace")
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy did not report {done_text!r}:\n{log.read_text()}")
    finally:
        proc.kill()
        proc.wait(timeout=10)


def assert_same_items(got: Path, want: Path) -> None:
    a, b = read_waypoint_file(got), read_waypoint_file(want)
    assert [(it.seq, it.frame, it.command) for it in a] == [
        (it.seq, it.frame, it.command) for it in b]
    for x, y in zip(a, b, strict=True):
        # MAVProxy truncates (int(x * 1e7)), so allow one count of 1e-7 deg / 1e-7 m.
        assert abs(x.x - y.x) <= 1.5e-7
        assert abs(x.y - y.y) <= 1.5e-7
        assert x.z == pytest.approx(y.z, abs=1e-4)


@pytest.mark.parametrize("name", ["square_local.waypoints", "square_global.waypoints"])
def test_mavproxy_wp_load_then_our_download_returns_the_same_items(
    rig: DaemonRig, tmp_path: Path, name: str
) -> None:
    assert rig.cli("mission", "clear")[0] == 0
    output = run_mavproxy(rig, tmp_path, f"wp load {EXAMPLES / name}",
                          "Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
    assert "Sent all" in output, output
    back = tmp_path / "back.waypoints"
    status, _, err = rig.cli("mission", "download", "-o", str(back))
    assert status == 0, err
    assert_same_items(back, EXAMPLES / name)
    stored = rig.stored()
    driven = [it for it in read_waypoint_file(EXAMPLES / name) if not it.is_home]
    assert len(stored.waypoints_enu) == len(driven)


def test_mavproxy_wp_save_downloads_what_our_cli_uploaded(rig: DaemonRig, tmp_path: Path) -> None:
    source = EXAMPLES / "square_local.yaml"
    assert rig.cli("upload", str(source))[0] == 0
    saved = tmp_path / "saved.waypoints"
    run_mavproxy(rig, tmp_path, f"wp save {saved}", "Saved")
    assert_same_items(saved, EXAMPLES / "square_local.waypoints")  # the same square, as MAVLink
