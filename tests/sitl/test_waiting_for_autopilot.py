"""The real daemon with no autopilot: it serves the ground station and says what it awaits."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import ROOT, free_udp_port

pytestmark = pytest.mark.sitl


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _start(tmp_path: Path, link: str, gcs_port: int) -> tuple[subprocess.Popen[bytes], Path]:
    log = tmp_path / "daemon.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("NOTIFY_SOCKET", None)
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "neurotrack", "run", "--link", link,
             "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--state-dir", str(tmp_path / "state")],
            cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    return proc, log


def _stop(proc: subprocess.Popen[bytes]) -> int:
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=20.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


def _wait_for_text(log: Path, text: str, proc: subprocess.Popen[bytes],
                   timeout_s: float = 30.0) -> str:
    deadline = time.monotonic() + timeout_s
    while text not in (content := log.read_text()):
        assert proc.poll() is None, content
        assert time.monotonic() < deadline, content
        time.sleep(0.05)
    return content


def test_status_shows_waiting_for_the_autopilot_before_any_appears(tmp_path: Path) -> None:
    link_port, gcs_port = free_udp_port(), free_udp_port()
    proc, log = _start(tmp_path, f"udpin:127.0.0.1:{link_port}", gcs_port)
    try:
        text = _wait_for_text(log, "event=ready", proc)
        assert (f"reason='waiting for a HEARTBEAT from autopilot 1/1 on "
                f"udpin:127.0.0.1:{link_port}'") in text
        status = subprocess.run(
            [sys.executable, "-m", "neurotrack", "status", "--to",
             f"udpout:127.0.0.1:{gcs_port}", "--json", "--timeout", "30"],
            cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
        assert status.returncode == 0, status.stderr
        assert json.loads(status.stdout)["state"] == "waiting"
    finally:
        assert _stop(proc) == 0
    text = log.read_text()
    assert text.count("waiting for a HEARTBEAT") == 1, "logged once on entry, not per tick"


def test_a_tcp_autopilot_that_refuses_is_named_with_its_error_once(tmp_path: Path) -> None:
    port = _free_tcp_port()
    proc, log = _start(tmp_path, f"tcp:127.0.0.1:{port}", free_udp_port())
    try:
        text = _wait_for_text(log, "(link: connection refused)", proc)
        assert (f"WARNING neurotrack.service.mavlink.wire event=link_down "
                f"link='tcp:127.0.0.1:{port}' problem='connection refused'") in text
        time.sleep(3.0)  # three more refused attempts: no new lines for them
    finally:
        assert _stop(proc) == 0
    text = log.read_text()
    assert text.count("problem='connection refused'") == 1, text
    assert text.count("(link: connection refused)") == 1, text
