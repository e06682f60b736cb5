"""The unit tier stays pure: no test under tests/unit opens a socket, starts a process or
reads the real clock (tests/conftest.py says what each tier may use)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parent

# Modules whose mere import means real I/O, processes, threads or time.
FORBIDDEN_MODULES = {"socket", "subprocess", "multiprocessing", "threading", "time", "select",
                     "selectors", "signal"}
# Names that are a real clock, a socket or a process wherever they come from.
FORBIDDEN_NAMES = {
    "MonotonicClock", "ScaledClock", "mavlink_connection",
    "create_subprocess_exec", "create_subprocess_shell", "openpty", "fork", "to_thread",
    "open_connection", "create_datagram_endpoint", "start_server",
}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] in FORBIDDEN_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] in FORBIDDEN_MODULES:
                found.append(node.module)
            found += [a.name for a in node.names if a.name in FORBIDDEN_NAMES]
        elif isinstance(node, ast.Attribute) and node.attr in FORBIDDEN_NAMES:
            found.append(node.attr)
        elif isinstance(node, ast.Name) and node.id in FORBIDDEN_NAMES:
            found.append(node.id)
    return sorted(set(found))


def _unit_files() -> list[Path]:
    return sorted(p for p in UNIT.glob("test_*.py") if p.name != Path(__file__).name)


@pytest.mark.parametrize("path", _unit_files(), ids=lambda p: p.name)
def test_a_unit_test_file_uses_no_socket_process_thread_or_real_clock(path: Path) -> None:
    assert _violations(path) == [], f"{path.name}: move these tests to tests/contract or tests/sitl"


def test_the_check_sees_a_socket_a_process_and_the_real_clock(tmp_path: Path) -> None:
    sample = tmp_path / "test_sample.py"
    sample.write_text("import socket\nfrom subprocess import run\nimport asyncio\n"
                      "from neurotrack.link.clock import ScaledClock\n"
                      "async def f():\n    await asyncio.to_thread(run)\n")
    assert _violations(sample) == ["ScaledClock", "socket", "subprocess", "to_thread"]
