"""Shared test fixtures, and the tier markers.

A test's tier is the folder it lives in, and each folder gives its tests the marker
of the same name, so ``pytest -m unit``, ``-m contract`` and ``-m sitl`` select
exactly the files under tests/unit, tests/contract and tests/sitl:

* ``unit``: pure and on a fake clock: no sockets, no child processes, no real
  clock or ``asyncio.sleep`` on real time, no files outside ``tmp_path`` except
  reading the repository's own files;
* ``contract``: one part against one real peer in this process: real sockets
  (UDP, TCP, AF_UNIX, a pty), the real clock;
* ``sitl``: real processes: the daemon against the simulator, the CLIs, and the
  tools they meet (systemd-analyze);
* ``ardupilot``: real processes against ArduPilot's own Rover SITL binary (skipped
  where it is absent; tests/ardupilot/conftest.py).
"""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

import pytest

# MAVLink 2 everywhere (signing needs it); must be set before pymavlink.mavutil is imported.
os.environ.setdefault("MAVLINK20", "1")

TIERS = ("unit", "contract", "sitl", "ardupilot")
_TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test with its tier: the first folder under tests/."""
    for item in items:
        parts = item.path.resolve().relative_to(_TESTS).parts
        if len(parts) > 1 and parts[0] in TIERS:
            item.add_marker(parts[0])


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--fault-matrix", metavar="PATH", default=None,
                     help="write the fault matrix's measured table (markdown) to PATH "
                          "(tests/sitl/faultmatrix.py; docs/RELIABILITY.md)")


_tier_seconds: defaultdict[str, float] = defaultdict(float)


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Add each test's set-up, call and teardown time to its tier's."""
    parts = Path(report.fspath).parts
    tier = next((part for part in parts[::-1] if part in TIERS), "other")
    _tier_seconds[tier] += report.duration


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter,
                            config: pytest.Config) -> None:
    """One line of time per tier (for CI's budget; docs/ARDUPILOT.md quotes the tier's),
    the ArduPilot flights flown a second time and why, and the fault matrix measured
    by the SITL tests that ran (if any did)."""
    import sys

    if _tier_seconds:
        terminalreporter.write_line("time per tier: " + ", ".join(
            f"{tier} {seconds:.0f} s" for tier, seconds in sorted(_tier_seconds.items())))
    flights = sys.modules.get("tests.ardupilot.flights")
    reflown = getattr(flights, "REFLOWN", None)
    if reflown:
        terminalreporter.write_sep("=", "ArduPilot flights flown again (the machine disturbed"
                                        " the first)")
        for line in reflown:
            terminalreporter.write_line(line)
    matrix = sys.modules.get("tests.sitl.faultmatrix")
    rows = getattr(matrix, "ROWS", None)
    if matrix is None or not rows:
        return
    text = matrix.table(rows)
    terminalreporter.write_sep("=", "fault matrix (simulated seconds)")
    terminalreporter.write_line(text)
    path = config.getoption("--fault-matrix")
    if path:
        Path(path).write_text(text + "\n")
