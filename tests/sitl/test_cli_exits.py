"""How the ``neurotrack`` command ends: closed pipes, Ctrl-C, a daemon that never answers."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from neurotrack.cli import COMMANDS

pytestmark = pytest.mark.sitl

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
NEUROTRACK = [sys.executable, "-m", "neurotrack"]


def silent_udp_port() -> tuple[socket.socket, int]:
    """A bound UDP socket that never answers (keeps the port taken while it lives)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock, sock.getsockname()[1]


@pytest.mark.parametrize("args", [["-h"], ["upload", "-h"], ["mission", "-h"], ["sim", "-h"],
                                  ["status", "-h"]], ids=" ".join)
def test_help_into_a_pipe_nobody_reads_ends_quietly(args: list[str]) -> None:
    read_end, write_end = os.pipe()
    os.close(read_end)  # like `| head -2` after head has exited: every write fails
    try:
        proc = subprocess.run([*NEUROTRACK, *args], stdout=write_end, stderr=subprocess.PIPE,
                              timeout=60, check=False)
    finally:
        os.close(write_end)
    assert proc.stderr == b""  # no BrokenPipeError, no "Exception ignored" at exit
    # 141 (128 + SIGPIPE) where our own print failed; argparse swallows its write errors
    assert proc.returncode in {0, 141}


def test_top_level_help_lists_every_command_and_every_mission_action() -> None:
    out = subprocess.run([*NEUROTRACK, "--help"], capture_output=True, text=True, timeout=60,
                         check=True).stdout
    listed = [line.split()[0] for line in out.splitlines() if line.startswith("  ")]
    assert listed == list(COMMANDS)
    mission_line = next(line for line in out.splitlines() if line.split()[:1] == ["mission"])
    for action in ("download", "clear", "set-current"):
        assert action in mission_line


def test_upload_to_nobody_says_so_at_the_first_timeout_and_ctrl_c_ends_it_cleanly() -> None:
    sock, port = silent_udp_port()
    url = f"udpout:127.0.0.1:{port}"
    proc = subprocess.Popen([*NEUROTRACK, "upload", str(EXAMPLES / "square_local.yaml"),
                             "--to", url], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stderr is not None
        began = time.monotonic()
        first = proc.stderr.readline().decode()  # blocks until the hint (or the end)
        waited_s = time.monotonic() - began
        assert first.startswith(f"no answer from 1/191 at {url}: is the daemon running and is "
                                "its ground-station endpoint this one?"), first
        assert waited_s < 6 * 1.5, "the hint comes at the first timeout, not after every retry"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sock.close()
    assert proc.returncode == 130
    assert b"Traceback" not in err
    assert err.strip().endswith(b"neurotrack upload: interrupted")


@pytest.mark.parametrize("action", [["download"], ["clear"], ["set-current", "1"]],
                         ids=" ".join)
def test_every_mission_action_to_nobody_says_who_did_not_answer(action: list[str]) -> None:
    sock, port = silent_udp_port()
    url = f"udpout:127.0.0.1:{port}"
    try:
        proc = subprocess.run([*NEUROTRACK, "mission", *action, "--to", url, "--timeout-s",
                               "0.3", "--retries", "1"], capture_output=True, text=True,
                              timeout=60, check=False)
    finally:
        sock.close()
    assert proc.returncode == 1
    hint = (f"no answer from 1/191 at {url}: is the daemon running and is its "
            "ground-station endpoint this one?")
    lines = proc.stderr.splitlines()
    assert lines[0] == f"{hint} (still trying)"  # at the first timeout
    assert lines[-1] == f"{action[0]} failed: {hint}"  # and when it gives up, as upload does
