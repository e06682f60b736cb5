"""Two daemons on one serial port: the second exits at once, naming the port and the holder."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.ptycable import PtyCable, cable_folder, can_make_cables

from .conftest import ROOT, free_udp_port

pytestmark = [pytest.mark.sitl,
              pytest.mark.skipif(not can_make_cables(), reason="needs /dev/shm and ptys")]


@pytest.fixture
def cable() -> Iterator[PtyCable]:
    with cable_folder() as folder:
        made = PtyCable(folder / "ttyACM0")
        made.plug()
        yield made
        made.close()


def _daemon(tmp: Path, name: str, device: Path) -> tuple[subprocess.Popen[bytes], Path]:
    log = tmp / f"{name}.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("NOTIFY_SOCKET", None)
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "neurotrack", "run", "--link", f"{device},115200",
             "--gcs", f"udpin:127.0.0.1:{free_udp_port()}", "--state-dir", str(tmp / name)],
            cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    return proc, log


def test_a_second_daemon_on_a_held_serial_port_exits_1_naming_port_and_holder(
        tmp_path: Path, cable: PtyCable) -> None:
    first, first_log = _daemon(tmp_path, "first", cable.path)
    try:
        deadline = time.monotonic() + 30.0
        while "event=ready" not in first_log.read_text():
            assert first.poll() is None, first_log.read_text()
            assert time.monotonic() < deadline, first_log.read_text()
            time.sleep(0.05)
        second, second_log = _daemon(tmp_path, "second", cable.path)
        status = second.wait(timeout=30.0)
        text = second_log.read_text()
        assert status == 1, text
        assert f"serial port {cable.path} is in use by pid {first.pid} (" in text
        assert "Traceback" not in text
        assert "[Errno" not in text
        assert first.poll() is None, "the first daemon keeps its port"
    finally:
        first.terminate()
        first.wait(timeout=20.0)
