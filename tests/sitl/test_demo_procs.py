"""The demo's process group, on real child processes: it always stops its children."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from neurotrack.sim.demo_procs import Child, ChildGroup


def _sleeper(tmp_path: Path, name: str, ignore_term: bool = False) -> Child:
    code = "import signal, time\n"
    if ignore_term:
        code += "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
    code += "print('ready', flush=True)\ntime.sleep(60)\n"
    return Child(name, [sys.executable, "-c", code], tmp_path / f"{name}.log")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _wait_ready(child: Child, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    # The log's first line is the command (which contains the word): match a whole line.
    while "ready" not in child.tail().splitlines() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert "ready" in child.tail().splitlines()


def test_child_group_stops_every_child_even_when_the_block_raises(tmp_path: Path) -> None:
    group = ChildGroup()
    started: list[Child] = []

    def run() -> None:
        with group:
            started.append(group.start(_sleeper(tmp_path, "a")))
            started.append(group.start(_sleeper(tmp_path, "b")))
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        run()
    a, b = started
    # Plain sleepers do not handle SIGTERM: they die of it, and the group says so.
    assert group.exit_statuses == {"a": -signal.SIGTERM, "b": -signal.SIGTERM}
    assert a.poll() is not None
    assert b.poll() is not None
    assert not any(_alive(pid) for pid in group.pids())


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace_period(tmp_path: Path) -> None:
    child = _sleeper(tmp_path, "stubborn", ignore_term=True)
    child.start()
    _wait_ready(child)
    started = time.monotonic()
    assert child.stop(grace_s=0.5) == -signal.SIGKILL
    assert time.monotonic() - started < 10.0


def test_children_die_with_a_parent_killed_by_sigkill(tmp_path: Path) -> None:
    parent_code = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from neurotrack.sim.demo_procs import Child\n"
        f"c = Child('orphan', [sys.executable, '-c', 'import time; time.sleep(60)'], "
        f"Path({str(tmp_path / 'orphan.log')!r}))\n"
        "c.start()\n"
        "print(c.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    with subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE,
                          text=True) as parent:
        assert parent.stdout is not None
        orphan_pid = int(parent.stdout.readline())
        try:
            assert _alive(orphan_pid)
            parent.kill()
            parent.wait(timeout=10)
            deadline = time.monotonic() + 10.0
            while _alive(orphan_pid) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert not _alive(orphan_pid)
        finally:
            parent.kill()
            with contextlib.suppress(ProcessLookupError):
                os.kill(orphan_pid, signal.SIGKILL)
