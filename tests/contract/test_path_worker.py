"""The path worker (neurotrack.service.worker): one real worker process, and its failures.

Contract tier: real child processes (spawned), real signals, the real clock. What is
claimed is what the daemon relies on: a job's result or exception comes back, a
worker that dies fails only the job it ran and is replaced, a runaway allocation
fails in the worker, shutdown does not wait for a running job.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest
from neurotrack.service.control.reference import PathRequest
from neurotrack.service.worker import PathWorker

from neurotrack.geometry import Pose
from neurotrack.waypoints import PathLimits, WaypointPath

LIMITS = PathLimits(cruise_speed_mps=1.5, max_accel_mps2=0.6, max_lateral_accel_mps2=0.8,
                    max_yaw_rate_rad_s=0.9, start_tau_s=0.5)
RESULT_S = 60.0  # real seconds a job may take, worker start-up included, on a loaded machine


class StubbornError(ValueError):
    """An exception pickle cannot rebuild (its __init__ wants two arguments)."""

    def __init__(self, a: int, b: int) -> None:
        super().__init__(f"stubborn {a}/{b}")


def raise_stubborn() -> None:
    raise StubbornError(1, 2)


@pytest.fixture
def worker() -> Iterator[PathWorker]:
    each = PathWorker()
    try:
        yield each
    finally:
        each.shutdown(wait=True, cancel_futures=True)


def _worker_pid(worker: PathWorker) -> int:
    pid = worker.submit(os.getpid).result(RESULT_S)
    assert isinstance(pid, int)
    return pid


def test_a_job_runs_in_another_process_and_its_result_comes_back(worker: PathWorker) -> None:
    assert worker.submit(math.hypot, 3.0, 4.0).result(RESULT_S) == 5.0
    assert _worker_pid(worker) != os.getpid()
    assert worker.in_process


def test_a_job_that_kills_its_worker_fails_alone_and_the_next_job_gets_a_new_one(
        worker: PathWorker) -> None:
    first = _worker_pid(worker)
    with pytest.raises(BrokenProcessPool):
        worker.submit(os._exit, 9).result(RESULT_S)
    second = _worker_pid(worker)
    assert second != first
    assert worker.starts == 2


def test_a_worker_killed_while_idle_is_replaced_at_the_next_job(worker: PathWorker) -> None:
    first = _worker_pid(worker)
    os.kill(first, signal.SIGKILL)  # as the kernel's OOM killer would
    deadline = time.monotonic() + RESULT_S
    while time.monotonic() < deadline:  # (the pool notices the death on its own thread)
        try:
            second = _worker_pid(worker)
        except BrokenProcessPool:
            continue
        if second != first:
            break
    assert second != first
    assert worker.submit(math.hypot, 6.0, 8.0).result(RESULT_S) == 10.0


def test_a_runaway_allocation_fails_in_the_worker_with_memory_error(worker: PathWorker) -> None:
    # 2 GiB against a cap of the worker's imports plus 512 MiB.
    with pytest.raises(MemoryError):
        worker.submit(bytearray, 2 << 30).result(RESULT_S)
    assert worker.info is not None
    assert worker.info.memory_limit.endswith("GB")
    assert worker.submit(len, bytearray(10)).result(RESULT_S) == 10  # the same worker goes on
    assert worker.starts == 1


def test_an_exception_pickle_cannot_rebuild_comes_back_as_its_builtin_base(
        worker: PathWorker) -> None:
    with pytest.raises(ValueError, match="stubborn 1/2") as caught:
        worker.submit(raise_stubborn).result(RESULT_S)
    assert type(caught.value) is ValueError
    assert worker.starts == 1  # the pool was not broken by it


def test_shutdown_does_not_wait_for_a_running_job() -> None:
    worker = PathWorker()
    pid = _worker_pid(worker)
    worker.submit(time.sleep, 60.0)
    time.sleep(0.2)
    began = time.monotonic()
    worker.shutdown(wait=True, cancel_futures=True)
    assert time.monotonic() - began < 10.0
    with pytest.raises(ProcessLookupError):  # (reaped: the pid is gone)
        os.kill(pid, 0)
    with pytest.raises(RuntimeError, match="after shutdown"):
        worker.submit(os.getpid)


def test_without_processes_the_work_runs_in_a_thread_of_this_process() -> None:
    worker = PathWorker(processes=False)
    try:
        assert worker.submit(os.getpid).result(RESULT_S) == os.getpid()
        assert not worker.in_process
    finally:
        worker.shutdown(wait=True)


def test_a_path_built_in_the_worker_is_the_path_built_here(worker: PathWorker) -> None:
    #   (0,0) --> (10,0) --> (10,10): one corner, from rest
    request = PathRequest(generation=1, points=((0.0, 0.0), (10.0, 0.0), (10.0, 10.0)),
                          limits=LIMITS, start_speed_mps=0.0, start_heading_rad=0.0,
                          start_pose=Pose(0.0, 0.0, 0.0), first_wp=1)
    tables = worker.submit(request.build_tables).result(RESULT_S)
    steps = WaypointPath.assemble(tables)
    for _ in range(10_000):
        try:
            next(steps)
        except StopIteration as done:
            loaded: WaypointPath = done.value
            break
    here = request.build()
    assert loaded.duration_s == here.duration_s
    for t in (0.0, 1.0, 5.0, 9.5, 14.0, here.duration_s):
        assert loaded.sample(t) == here.sample(t)


def test_a_worker_that_cannot_start_leaves_the_work_to_a_thread(tmp_path: Path) -> None:
    # A main module without the __name__ guard: every spawned worker runs it again and
    # dies starting (multiprocessing refuses to spawn while bootstrapping), as a
    # worker does wherever no process can be had.
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import logging, os, time\n"
        "from neurotrack.service.worker import PathWorker\n"
        "logging.basicConfig(level=logging.WARNING)\n"
        "worker = PathWorker()\n"
        "worker.start()\n"
        "for _ in range(1200):\n"
        "    if not worker.in_process:\n"
        "        break\n"
        "    time.sleep(0.05)\n"
        "print('verdict', worker.in_process, worker.submit(os.getpid).result(30) == os.getpid())\n"
        "worker.shutdown()\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=RESULT_S, check=False)
    assert done.returncode == 0, done.stderr
    assert "verdict False True" in done.stdout
    assert "event=path_worker_unavailable" in done.stderr


def test_a_worker_ends_when_the_process_that_started_it_is_killed(tmp_path: Path) -> None:
    script = tmp_path / "owner.py"
    script.write_text(
        "import os, sys, time\n"
        "from neurotrack.service.worker import PathWorker\n"
        "if __name__ == '__main__':\n"
        "    worker = PathWorker()\n"
        "    print(worker.submit(os.getpid).result(60), flush=True)\n"
        "    time.sleep(120)\n")
    with subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                          text=True) as owner:
        try:
            assert owner.stdout is not None
            pid = int(owner.stdout.readline())
        finally:
            owner.kill()  # SIGKILL: no shutdown, no atexit
            owner.wait(RESULT_S)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and Path(f"/proc/{pid}").exists():
        time.sleep(0.05)
    assert not Path(f"/proc/{pid}").exists(), "the worker outlived the process that started it"
