"""The fixed-rate loop with a fake clock: absolute deadlines, skipped ticks, statistics."""

from __future__ import annotations

import asyncio
import itertools
import math

import pytest
from neurotrack.service.control.scheduler import (
    LoopStats,
    RateScheduler,
    TickTiming,
    percentile,
    run_fixed_rate,
)

from neurotrack.link.clock import FakeClock


def test_deadlines_are_absolute_and_do_not_drift_over_10000_ticks() -> None:
    # Each wake-up comes 0.3 ms late (a sleep(period) loop would drift 3 s by the end).
    sched = RateScheduler(rate_hz=100.0, start_s=5.0)
    for k in range(10_000):
        timing = sched.on_wake(sched.next_deadline_s + 0.0003)
        assert timing.index == k
        assert timing.missed == 0
    assert sched.next_deadline_s == pytest.approx(5.0 + 10_000 * 0.01, abs=1e-9)
    assert timing.jitter_s == pytest.approx(0.0003, abs=1e-9)


async def test_the_asyncio_pump_on_a_fake_clock_keeps_the_grid_for_10000_ticks() -> None:
    clock = FakeClock(start_s=1.0)
    starts: list[float] = []

    async def tick(timing: TickTiming) -> None:
        starts.append(timing.now_s)
        clock.advance(0.0004)  # the tick's work takes time too

    stop = asyncio.Event()
    sched = await run_fixed_rate(clock, 50.0, tick, stop, max_ticks=10_000)
    assert sched.ticks == 10_000
    assert sched.missed_total == 0
    assert starts[-1] == pytest.approx(1.0 + 9_999 * 0.02, abs=1e-9)
    assert max(abs(t - (1.0 + k * 0.02)) for k, t in enumerate(starts)) < 1e-9


def test_a_slow_tick_skips_and_counts_missed_ticks_instead_of_bunching() -> None:
    sched = RateScheduler(rate_hz=10.0, start_s=0.0)
    assert sched.on_wake(0.0).index == 0
    # The tick at 0.0 overran until 0.35: deadlines 0.1, 0.2, 0.3 have passed.
    late = sched.on_wake(0.35)
    assert late.index == 3
    assert late.missed == 2  # 0.1 and 0.2 skipped; 0.3 runs (late by 50 ms)
    assert late.jitter_s == pytest.approx(0.05)
    assert late.dt_s == pytest.approx(0.3)  # the control step covers the gap
    assert sched.next_deadline_s == pytest.approx(0.4)  # back on the grid, no burst
    on_time = sched.on_wake(0.4)
    assert on_time.missed == 0
    assert on_time.dt_s == pytest.approx(0.1)
    assert sched.missed_total == 2


async def test_the_pump_runs_one_tick_after_a_stall_not_a_burst() -> None:
    clock = FakeClock()
    timings: list[TickTiming] = []

    async def tick(timing: TickTiming) -> None:
        timings.append(timing)
        if timing.index == 3:
            clock.advance(0.095)  # a 95 ms stall at 100 Hz

    await run_fixed_rate(clock, 100.0, tick, asyncio.Event(), max_ticks=10)
    after = timings[4]
    # The stall ends at 0.125: deadlines 0.04 .. 0.12 have passed. One tick runs for
    # the newest (0.12), the eight before it are skipped and counted.
    assert after.index == 12
    assert after.missed == 8
    assert after.jitter_s == pytest.approx(0.005)
    assert [t.index for t in timings[4:]] == list(range(12, 18))
    assert all(t.missed == 0 for t in timings[5:])


def test_a_wake_up_a_hair_early_counts_as_on_time_not_as_the_previous_tick() -> None:
    sched = RateScheduler(rate_hz=50.0, start_s=0.0)
    sched.on_wake(0.0)
    timing = sched.on_wake(0.02 - 1e-12)
    assert timing.index == 1
    assert timing.missed == 0


def test_stats_report_jitter_compute_and_pose_age_quantiles() -> None:
    stats = LoopStats(window=1000)
    sched = RateScheduler(rate_hz=100.0, start_s=0.0)
    for k in range(100):
        timing = sched.on_wake(k * 0.01 + (0.002 if k % 10 == 0 else 0.0001))
        stats.record(timing, compute_s=1e-4 * (1 + k % 2), pose_age_s=0.005)
    summary = stats.summary(now_s=1.0)
    assert summary.ticks == 100
    assert summary.missed == 0
    assert summary.jitter_p50_s == pytest.approx(0.0001, abs=1e-9)
    assert summary.jitter_max_s == pytest.approx(0.002, abs=1e-9)
    assert summary.jitter_p99_s > 0.0015
    assert summary.compute_p50_s == pytest.approx(1.5e-4, abs=1e-9)
    assert summary.compute_max_s == pytest.approx(2e-4)
    assert summary.pose_age_p50_s == pytest.approx(0.005)
    assert summary.rate_hz == 100.0


def test_percentile_interpolates_and_is_nan_when_empty() -> None:
    assert percentile([1.0, 2.0, 3.0, 4.0], 0.5) == 2.5
    assert percentile([3.0, 1.0, 2.0], 1.0) == 3.0
    assert math.isnan(percentile([], 0.5))


def test_a_bad_rate_is_refused() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        RateScheduler(rate_hz=0.0, start_s=0.0)


async def test_the_grid_aligns_to_pose_arrivals_without_bunching_ticks() -> None:
    # Poses arrive at 50 Hz, 5 ms after each deadline of the unaligned grid, so an
    # unaligned loop always uses a pose 15 ms old.
    clock = FakeClock(start_s=0.0)
    period = 0.02
    ages: list[float] = []
    starts: list[float] = []

    def pose_stamp() -> float | None:
        # The newest pose that has arrived by now: at k * period + 5 ms.
        now = clock.now()
        k = math.floor((now - 0.005) / period)
        return None if k < 0 else k * period + 0.005

    async def tick(timing: TickTiming) -> None:
        stamp = pose_stamp()
        if stamp is not None:
            ages.append(timing.now_s - stamp)
        starts.append(timing.now_s)

    sched = await run_fixed_rate(clock, 50.0, tick, asyncio.Event(), max_ticks=600,
                                 pose_stamp=pose_stamp)
    assert ages[5] > 0.014  # unaligned at first
    assert max(ages[-100:]) < 0.0035  # then within the 2 ms margin (+ the last step)
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert min(gaps) >= period * 0.99 - 1e-12  # never more than 1 % shorter
    assert max(gaps) <= period * 1.01 + 1e-12
    assert sched.missed_total == 0
