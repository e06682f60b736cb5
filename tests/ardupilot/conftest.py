"""The ArduPilot tier: the real daemon against ArduPilot's real Rover SITL.

Every test here is marked ``ardupilot`` (tests/conftest.py) and needs ArduPilot's ``ardurover`` SITL
binary (``$ARDUPILOT_SITL``, else ``../shared/ardupilot/`` next to the repository;
see ``procs.find_ardupilot``). Without it each test is skipped with a one-line
reason, so a clone without the binary still passes.

Each test starts its own SITL in its own temporary folder on free ports, the real
``neurotrack run`` with the stock config, and judges from ArduPilot's own reports
on a separate connection (``observer.py``). Time runs ``SPEEDUP`` times faster on
both (ArduPilot's ``--speedup``, the daemon's ``--speedup``); 5x was chosen by
comparing 1x, 5x and 10x (docs/ARDUPILOT.md, "Speed-up"). An autouse check fails
a test that leaves any child process behind.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from .procs import ArduPilotDist, find_ardupilot

SPEEDUP = float(os.environ.get("NEUROTRACK_ARDUPILOT_SPEEDUP", "5"))


@pytest.fixture(scope="session")
def ardupilot() -> ArduPilotDist:
    """ArduPilot's SITL, or the test is skipped saying why."""
    found = find_ardupilot()
    if isinstance(found, str):
        pytest.skip(found)
    return found


def _children() -> list[int]:
    """Live child processes of this one (Linux /proc; empty elsewhere)."""
    me = os.getpid()
    out = []
    for entry in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = entry.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == me and fields[0] != "Z":
                out.append(int(entry.parent.name))
    return out


@pytest.fixture(autouse=True)
def _no_process_outlives_the_test() -> Iterator[None]:
    before = set(_children())
    yield
    left = [pid for pid in _children() if pid not in before]
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert not left, f"processes left running by the test: {left}"
