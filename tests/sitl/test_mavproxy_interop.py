"""A real third-party client: MAVProxy loads missions into the running daemon.

MAVProxy runs headless (``--non-interactive``) aimed at the daemon's mission
server (target 1/191); its commands are given with ``--cmd`` (a non-interactive
MAVProxy does not read stdin). ``wp load`` uploads a QGC WPL file with
MISSION_ITEM_INT, local x/y scaled by 1e7 as MAVProxy does, and our
``mission download`` must return the same items. The other way round, MAVProxy's
``wp save`` downloads what our CLI uploaded and writes it as a QGC WPL file.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.mission.files import read_waypoint_file
from neurotrack.service.parameters import ParamTable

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


class MavproxySession:
    """An interactive MAVProxy aimed at the daemon (target 1/191), fed commands on stdin.

    ``master`` is where MAVProxy connects: the daemon's ground-station endpoint, or an
    autopilot that routes to the daemon (tests/ardupilot). A non-interactive MAVProxy
    runs its ``--cmd`` before it has the parameters; an interactive one reads stdin, so
    each command can wait for the output it causes.
    """

    def __init__(self, master: str, folder: Path) -> None:
        cmd = [sys.executable, str(MAVPROXY), "--master", master, "--target-system", "1",
               "--target-component", "191", "--no-state"]
        self.log = folder / "mavproxy.log"
        self._out = self.log.open("wb")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=self._out,
                                     stderr=subprocess.STDOUT, cwd=folder,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.began = time.monotonic()
        self.fetch_s = math.nan  # from detecting the daemon to having its parameters [s]

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait(self, pattern: str, timeout_s: float = 30.0, after: int = 0) -> str:
        """Until ``pattern`` (a regex) appears past character ``after`` of the output."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = rx.search(self.text(), after)
            if found is not None:
                return found.group(0)
            assert self.proc.poll() is None, self.text()
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy did not print {pattern!r}:\n{self.text()}")

    def command(self, line: str, expect: str, timeout_s: float = 15.0) -> str:
        mark = len(self.text())
        assert self.proc.stdin is not None
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()
        return self.wait(expect, timeout_s, after=mark)

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self._out.close()


@pytest.fixture
def mavproxy(rig: DaemonRig, tmp_path: Path) -> Iterator[MavproxySession]:
    session = MavproxySession(rig.to, tmp_path)
    try:
        session.wait(r"Detected vehicle 1:191")
        detected = time.monotonic()
        session.wait(r"Received \d+ parameters")
        session.fetch_s = time.monotonic() - detected
        yield session
    finally:
        session.close()


def _saved(rig: DaemonRig) -> dict[str, object]:
    path = rig.state_dir / "params.json"
    values: dict[str, object] = json.loads(path.read_text())["values"] if path.exists() else {}
    return values


def test_mavproxy_param_show_lists_the_daemons_tuning_with_the_configs_values(
        mavproxy: MavproxySession) -> None:
    received = int(mavproxy.wait(r"Received (\d+) parameters").split()[1])
    # limits, path settings, the neural gains (B and D as one), as the stock config has them
    assert received == len(ParamTable(load_config(None)).params)
    assert received >= 17
    # MAVFTP is refused at once, so the parameters came within a few seconds, not after
    # MAVProxy's FTP timeout (11.7 s measured before the refusal existed).
    assert "FTP: request timed out" not in mavproxy.text()
    assert mavproxy.fetch_s < 5.0
    print(f"parameters {mavproxy.fetch_s:.1f} s after MAVProxy detected the daemon")
    mavproxy.command("param show *", r"PATH_TURN_R\s+\S+")
    text = mavproxy.text()
    config, table = load_config(None), ParamTable(load_config(None))
    expected = {"CTRL_K2": 5.0, "CTRL_BD": 3.0}  # the neural tracker's defaults (the paper's)
    for name in ("LIM_SPEED", "PATH_CRUISE", "PATH_TURN_R"):
        param = table.find(name)
        assert param is not None, name
        section, key = param.keys[0].split(".")
        expected[name] = getattr(getattr(config, section), key)  # the stock config's value
    for name, value in expected.items():
        shown = re.search(rf"^{name}\s+(\S+)", text, re.M)
        assert shown is not None, (name, text)
        assert float(shown.group(1)) == pytest.approx(value, rel=1e-6), name  # (float32)


def test_mavproxy_param_set_is_validated_applied_and_kept_and_a_bad_one_refused(
        rig: DaemonRig, mavproxy: MavproxySession) -> None:
    before = _saved(rig)
    mavproxy.command("param set PATH_CRUISE 0.6", r"PATH_CRUISE = 0\.6 m/s, applies now")
    deadline = time.monotonic() + 10.0
    while _saved(rig).get("path.cruise_speed_mps") != 0.6:
        assert time.monotonic() < deadline, _saved(rig)
        time.sleep(0.1)
    shown = mavproxy.command("param show PATH_CRUISE", r"PATH_CRUISE\s+\S+").split()[1]
    assert float(shown) == pytest.approx(0.6, rel=1e-6)
    refused = mavproxy.command("param set LIM_SPEED 25", r"refused LIM_SPEED = 25: .*")
    assert "limits.max_speed_mps: must be <= 20 m/s, got 25" in refused
    mavproxy.wait(r"Failed to set LIM_SPEED to 25")
    # a value that breaks a cross check is refused the same way (cruise <= top speed)
    mavproxy.command("param set PATH_CRUISE 1.5",
                     r"refused PATH_CRUISE = 1\.5: path\.cruise_speed_mps: must be <= "
                     r"limits\.max_speed_mps")
    time.sleep(1.0)  # (a delayed save would have landed by now)
    assert _saved(rig) == {**before, "path.cruise_speed_mps": 0.6}
    assert "event=param_set name=PATH_CRUISE value=0.6" in rig.logs()
