"""The virtual-time test loop (tests/virtual_time.py) with work in a worker thread.

Contract tier: a real thread and the real clock. While a job from ``asyncio.to_thread``
runs, the loop must not skip ahead from timer to timer (it did: 0.1 real s of a job
was 16 s of loop time, so a path build that a loaded machine delayed ran
tests/contract/test_daemon_memory.py past its loop-time bounds); it counts the real
time the job takes ``cpu_scale`` times over, as it counts its own CPU time.
"""

from __future__ import annotations

import asyncio
import time

from tests.virtual_time import run_virtual

JOB_S = 0.05


def test_a_job_in_a_worker_thread_costs_loop_time_as_the_loops_own_cpu_does() -> None:
    scale = 4.0

    async def main() -> tuple[float, float, int]:
        loop = asyncio.get_running_loop()
        ticks = 0
        stop = asyncio.Event()

        async def ticker() -> None:  # timers keep firing meanwhile, as the daemon's do
            nonlocal ticks
            while not stop.is_set():
                await asyncio.sleep(0.02)
                ticks += 1

        task = asyncio.create_task(ticker())
        began_loop, began_real = loop.time(), time.monotonic()
        async with asyncio.timeout(1.0):  # loop seconds: far more than JOB_S * scale
            await asyncio.to_thread(time.sleep, JOB_S)
        spent_loop, spent_real = loop.time() - began_loop, time.monotonic() - began_real
        stop.set()
        await task
        return spent_loop, spent_real, ticks

    spent_loop, spent_real, ticks = run_virtual(main, cpu_scale=scale)
    assert spent_loop >= 0.9 * JOB_S * scale
    assert spent_loop <= spent_real * scale + 0.1  # + the loop's own CPU, scaled
    assert ticks >= 1  # the ticker was not held up by the job
