"""The real clock both ends run: ``neurotrack.link.clock.ScaledClock`` and the fixed-rate
pump on ``time.monotonic()`` (the fake-clock behaviour of the same pump is pinned in
tests/unit/test_loop.py, the fake clock itself in tests/unit/test_link_clock.py)."""

from __future__ import annotations

import asyncio
import math

import pytest
from neurotrack.service.control.scheduler import LoopStats, TickTiming, run_fixed_rate

from neurotrack.link.clock import ScaledClock


async def test_the_real_clock_pump_holds_its_rate() -> None:
    clock = ScaledClock(speedup=1.0)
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
    clock = ScaledClock(speedup=10.0)
    assert clock.real_seconds(1.0) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="speedup"):
        ScaledClock(speedup=0.0)


class _Real:
    """A hand-moved stand-in for time.monotonic."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_scaled_clock_counts_speedup_seconds_per_real_second_from_its_creation() -> None:
    real = _Real()
    clock = ScaledClock(8.0, monotonic=real)
    assert clock.now() == 0.0
    real.t += 0.5
    assert clock.now() == pytest.approx(4.0)
    assert clock.speedup == 8.0
    assert clock.real_seconds(4.0) == pytest.approx(0.5)


@pytest.mark.parametrize("speedup", [0.0, -1.0, math.inf, math.nan])
def test_a_scaled_clock_refuses_a_speedup_that_is_not_finite_and_positive(speedup: float) -> None:
    with pytest.raises(ValueError, match="speedup must be a finite number > 0"):
        ScaledClock(speedup)


@pytest.mark.parametrize("wait_s", [-1e-3, 6e-3, math.nan])
def test_a_precise_wait_outside_0_to_5_ms_is_refused(wait_s: float) -> None:
    with pytest.raises(ValueError, match="precise_wait_s"):
        ScaledClock(precise_wait_s=wait_s)


def test_the_default_clock_waits_in_asyncio_only() -> None:
    assert ScaledClock().precise_wait_s == 0.0


async def test_sleep_until_a_past_time_returns_without_moving_a_scaled_clock_back() -> None:
    real = _Real()
    clock = ScaledClock(2.0, precise_wait_s=1e-3, monotonic=real)
    real.t += 1.0
    await clock.sleep_until(0.5)  # already passed: yields once, never sleeps
    assert clock.now() == pytest.approx(2.0)
