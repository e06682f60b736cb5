"""Under journald the real daemon's lines carry their syslog priority (``<N>`` prefixes).

The test plays systemd: the daemon's stderr is a file, and ``JOURNAL_STREAM`` names
that file's device and inode, as systemd names the journal stream it connects. It
plays the autopilot too (HEARTBEAT, ATTITUDE and LOCAL_POSITION_NED from 1/1 over
UDP), with one pose 50 m off the other so the daemon has a warning to write. The
verdict is read from the bytes the process wrote.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from .conftest import ROOT, free_udp_port

pytestmark = pytest.mark.sitl
PRIORITY_LINE = re.compile(r"^<([0-7])>(DEBUG|INFO|WARNING|ERROR|CRITICAL) ")
EXPECTED = {"DEBUG": "7", "INFO": "6", "WARNING": "4", "ERROR": "3", "CRITICAL": "2"}


def _run_daemon(tmp_path: Path, journal: bool) -> str:
    port = free_udp_port()
    err_path = tmp_path / f"stderr-{journal}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("NOTIFY_SOCKET", None)
    with err_path.open("wb") as err:
        st = os.fstat(err.fileno())
        other = os.stat(tmp_path)  # a stream that is not this one
        env["JOURNAL_STREAM"] = (f"{st.st_dev}:{st.st_ino}" if journal
                                 else f"{other.st_dev}:{other.st_ino}")
        proc = subprocess.Popen(
            [sys.executable, "-m", "neurotrack", "run", "--link", f"udpin:127.0.0.1:{port}",
             "--gcs", "none", "--state-dir", str(tmp_path / f"state-{journal}")],
            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err)
    try:
        autopilot = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1)
        deadline = time.monotonic() + 30.0
        t_ms = 1000
        while "event=pose_rejected" not in err_path.read_text():
            assert proc.poll() is None, err_path.read_text()
            assert time.monotonic() < deadline, err_path.read_text()
            autopilot.mav.heartbeat_send(10, 3, 1, 0, 3)
            for north_m in (0.0, 50.0):  # the second is a jump the gate rejects
                t_ms += 20
                autopilot.mav.attitude_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                autopilot.mav.local_position_ned_send(t_ms, north_m, 0.0, 0.0, 0.0, 0.0, 0.0)
            time.sleep(0.1)
        autopilot.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20.0) == 0
    return err_path.read_text()


def test_with_journal_stream_every_line_starts_with_its_syslog_priority(tmp_path: Path) -> None:
    text = _run_daemon(tmp_path, journal=True)
    lines = text.splitlines()
    assert lines
    for line in lines:
        match = PRIORITY_LINE.match(line)
        assert match is not None, line
        assert match.group(1) == EXPECTED[match.group(2)], line
    warnings = [line for line in lines if line.startswith("<4>")]
    assert any("event=pose_rejected" in line for line in warnings), text
    assert any(line.startswith("<6>INFO ") and "event=ready" in line for line in lines), text


def test_a_journal_stream_that_is_not_stderr_gets_no_prefix(tmp_path: Path) -> None:
    text = _run_daemon(tmp_path, journal=False)
    assert "event=pose_rejected" in text
    assert not any(line.startswith("<") for line in text.splitlines()), text
