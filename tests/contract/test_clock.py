"""The real clock: ``MonotonicClock`` and the fixed-rate pump on ``time.monotonic()``
(the fake-clock behaviour of the same pump is pinned in tests/unit/test_loop.py)."""

from __future__ import annotations

import asyncio

import pytest
from neurotrack.service.clock import MonotonicClock
from neurotrack.service.control.scheduler import LoopStats, TickTiming, run_fixed_rate


async def test_the_real_clock_pump_holds_its_rate() -> None:
    clock = MonotonicClock(speedup=1.0)
    stats = LoopStats()

    async def tick(timing: TickTiming) -> None:
        return None

    began = clock.now()
    sched = await run_fixed_rate(clock, 100.0, tick, asyncio.Event(), max_ticks=50,
                                 stats=stats)
    elapsed = clock.now() - began
    assert sched.ticks == 50
    # 49 periods of 10 ms; a loaded machine may add a few ms, never remove any.
    assert 0.485 <= elapsed < 1.5


def test_a_scaled_clock_runs_faster_than_real_time() -> None:
    clock = MonotonicClock(speedup=10.0)
    assert clock.real_seconds(1.0) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="speedup"):
        MonotonicClock(speedup=0.0)
