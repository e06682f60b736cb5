"""The fixed-rate loop: absolute deadlines, skipped (never bunched) late ticks, statistics.

Tick k is due at ``t_k = start + k * period`` (computed by multiplication, so it
never drifts the way ``sleep(period)`` does). A tick that wakes after a later
deadline has passed runs once, for the newest deadline, and counts the ones it
skipped: a late control loop must not fire a burst of stale commands to catch up.

:class:`RateScheduler` and :class:`LoopStats` are plain classes fed times; unit
tests drive them with a fake clock. :func:`run_fixed_rate` is the thin asyncio
pump that sleeps until each deadline and calls the tick.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from neurotrack.link.clock import Clock

_EARLY_TOLERANCE = 1e-9  # relative: a wake-up this close before a deadline counts as on time


@dataclass(frozen=True, slots=True)
class TickTiming:
    """When one tick ran, relative to its deadline.

    Attributes:
        index: tick number k (deadline t_k = start + k * period).
        deadline_s: t_k [s].
        now_s: clock time the tick started [s].
        jitter_s: now - t_k [s] (>= 0 unless the wake-up was early).
        missed: deadlines skipped since the previous tick (0 when on time).
        dt_s: control period this tick stands for: (k - previous k) * period [s].
    """

    index: int
    deadline_s: float
    now_s: float
    jitter_s: float
    missed: int
    dt_s: float


class RateScheduler:
    """Absolute deadlines at a fixed rate.

    Args:
        rate_hz: ticks per second (> 0).
        start_s: time of tick 0 [s].
    """

    def __init__(self, rate_hz: float, start_s: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be a finite number > 0, got {rate_hz}")
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.start_s = start_s
        self._next_index = 0
        self._last_index: int | None = None
        self.missed_total = 0
        self.ticks = 0

    def deadline(self, index: int) -> float:
        """t_k [s]."""
        return self.start_s + index * self.period_s

    @property
    def next_deadline_s(self) -> float:
        """The deadline of the next tick [s]."""
        return self.deadline(self._next_index)

    def on_wake(self, now_s: float) -> TickTiming:
        """Account for a wake-up at ``now_s``; returns the tick to run.

        The tick is the newest deadline that has passed (or the expected one if
        the wake-up came a hair early); any deadlines in between are skipped.
        """
        elapsed = (now_s - self.start_s) * self.rate_hz
        newest = math.floor(elapsed + _EARLY_TOLERANCE * max(1.0, abs(elapsed)))
        index = max(self._next_index, newest)
        missed = index - self._next_index
        previous = self._last_index
        dt_s = self.period_s if previous is None else (index - previous) * self.period_s
        deadline = self.deadline(index)
        self._next_index = index + 1
        self._last_index = index
        self.missed_total += missed
        self.ticks += 1
        return TickTiming(index, deadline, now_s, now_s - deadline, missed, dt_s)


    def shift(self, delta_s: float) -> None:
        """Move the whole grid of future deadlines by ``delta_s`` [s] (see PhaseAligner)."""
        self.start_s += delta_s


class PhaseAligner:
    """Moves the tick grid so that deadlines fall just after pose arrivals.

    With a pose stream at (a divisor of) the loop rate, the age of the pose a tick
    uses depends only on the phase between the two clocks: anything from ~0 to a
    full period, fixed for a whole run. This nudges the grid's phase, a bounded
    step per pose, until deadlines land ``margin_s`` after arrivals. The steps are
    at most ``max_step_s`` (default 1 % of a period), so a period is never
    shortened or stretched by more than that: no bunching, no visible jitter.
    With an unrelated pose rate the error wanders and the steps average out.

    Args:
        period_s: the loop period [s].
        margin_s: wanted delay from a pose's arrival to the next deadline [s].
        gain: fraction of the phase error corrected per pose (0, 1].
        max_step_s: largest shift per pose [s].
    """

    def __init__(self, period_s: float, margin_s: float, gain: float = 0.1,
                 max_step_s: float | None = None) -> None:
        self.period_s = period_s
        self.margin_s = margin_s
        self.gain = gain
        self.max_step_s = 0.01 * period_s if max_step_s is None else max_step_s
        self._last_stamp_s: float | None = None

    def update(self, scheduler: RateScheduler, pose_stamp_s: float | None) -> float:
        """Feed the latest pose stamp [s]; returns the shift applied to the grid [s]."""
        if pose_stamp_s is None or pose_stamp_s == self._last_stamp_s:
            return 0.0
        self._last_stamp_s = pose_stamp_s
        error_s = math.remainder(pose_stamp_s + self.margin_s - scheduler.start_s,
                                 self.period_s)
        step_s = min(max(self.gain * error_s, -self.max_step_s), self.max_step_s)
        scheduler.shift(step_s)
        return step_s


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) of values by linear interpolation; NaN if empty."""
    if not values:
        return math.nan
    ordered = sorted(values)
    pos = q * (len(ordered) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


@dataclass(frozen=True, slots=True)
class StatsSummary:
    """Loop statistics over the recent window (times in seconds).

    Attributes:
        ticks: ticks run since start.
        missed: deadlines skipped since start.
        rate_hz: ticks per second over the last second of clock time.
        jitter_p50_s, jitter_p99_s, jitter_max_s: |now - deadline| quantiles [s].
        compute_p50_s, compute_p99_s, compute_max_s: tick compute time quantiles [s].
        pose_age_p50_s, pose_age_p99_s: age of the pose used by a tick [s].
    """

    ticks: int
    missed: int
    rate_hz: float
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float
    compute_p50_s: float
    compute_p99_s: float
    compute_max_s: float
    pose_age_p50_s: float
    pose_age_p99_s: float


class LoopStats:
    """Jitter, compute time and pose age of recent ticks, and the achieved rate.

    Args:
        window: how many recent ticks the quantiles cover.
    """

    def __init__(self, window: int = 4096) -> None:
        self._jitter: deque[float] = deque(maxlen=window)
        self._compute: deque[float] = deque(maxlen=window)
        self._pose_age: deque[float] = deque(maxlen=window)
        self._starts: deque[float] = deque()
        self.ticks = 0
        self.missed = 0

    def record(self, timing: TickTiming, compute_s: float, pose_age_s: float | None) -> None:
        """Add one completed tick."""
        self.ticks += 1
        self.missed += timing.missed
        self._jitter.append(abs(timing.jitter_s))
        self._compute.append(compute_s)
        if pose_age_s is not None:
            self._pose_age.append(pose_age_s)
        self._starts.append(timing.now_s)
        while self._starts and self._starts[0] <= timing.now_s - 1.0:
            self._starts.popleft()

    def rate_hz(self, now_s: float) -> float:
        """Ticks started in the last second of clock time [Hz]."""
        starts = self._starts
        while starts and starts[0] <= now_s - 1.0:
            starts.popleft()
        return float(len(starts))

    def summary(self, now_s: float) -> StatsSummary:
        """Quantiles over the window (O(window log window): not for every tick)."""
        jit, comp, age = list(self._jitter), list(self._compute), list(self._pose_age)
        return StatsSummary(
            self.ticks, self.missed, self.rate_hz(now_s),
            percentile(jit, 0.5), percentile(jit, 0.99), max(jit, default=math.nan),
            percentile(comp, 0.5), percentile(comp, 0.99), max(comp, default=math.nan),
            percentile(age, 0.5), percentile(age, 0.99),
        )


async def run_fixed_rate(
    clock: Clock,
    rate_hz: float,
    tick: Callable[[TickTiming], Awaitable[None]],
    stop: asyncio.Event,
    *,
    max_ticks: int | None = None,
    perf_counter: Callable[[], float] = time.perf_counter,
    stats: LoopStats | None = None,
    pose_age: Callable[[float], float | None] | None = None,
    pose_stamp: Callable[[], float | None] | None = None,
) -> RateScheduler:
    """Call ``tick`` at each deadline until ``stop`` is set (or ``max_ticks`` ran).

    Args:
        clock: the daemon clock (deadlines are in its time).
        rate_hz: tick rate [Hz].
        tick: the work of one tick (a coroutine function; its run time is the compute time).
        stop: set it to end the loop after the current tick.
        max_ticks: bound on ticks (tests); None = until stopped.
        perf_counter: real-time counter for compute time [s].
        stats: if given, every tick is recorded into it.
        pose_age: if given, called with the tick's time to get the pose age it used.
        pose_stamp: if given, returns the latest pose's stamp [s]; the grid's phase is
            then aligned to pose arrivals (:class:`PhaseAligner`).

    Returns:
        The scheduler (for its counters).
    """
    scheduler = RateScheduler(rate_hz, clock.now())
    aligner = PhaseAligner(scheduler.period_s, margin_s=0.1 * scheduler.period_s)
    while not stop.is_set() and (max_ticks is None or scheduler.ticks < max_ticks):
        await clock.sleep_until(scheduler.next_deadline_s)
        if stop.is_set():
            break
        timing = scheduler.on_wake(clock.now())
        began = perf_counter()
        await tick(timing)
        compute_s = perf_counter() - began
        if stats is not None:
            stats.record(timing, compute_s, None if pose_age is None else pose_age(timing.now_s))
        if pose_stamp is not None:
            aligner.update(scheduler, pose_stamp())
    return scheduler
