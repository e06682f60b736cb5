"""The clocks both ends run: monotonic seconds, real time or accelerated, and a fake one.

Everything time-dependent in the daemon (the fixed-rate loop, the safety timeouts,
mission-protocol retries) and in the simulator (physics steps, stream rates, the
GUIDED 3 s timeout, fault times) reads one injected :class:`Clock`, so that

* on the rover it is ``time.monotonic()`` (never wall time: NTP steps would look
  like stale poses or missed ticks);
* in accelerated SITL (``--speedup N``, loopback links only) both processes run a
  :class:`ScaledClock` N times faster than real time, so timeouts and rates keep
  their simulated meaning on both sides of the link;
* in unit tests it is a :class:`FakeClock` that moves only when told to.

Precise wake-ups (opt-in, the daemon's control loop). asyncio waits in epoll,
whose timeout CPython rounds *up* to whole milliseconds, so a plain
``asyncio.sleep`` returns 0..1 ms (plus scheduling latency) after its deadline.
With ``precise_wait_s > 0`` :meth:`ScaledClock.sleep_until` sleeps through asyncio
only until ``precise_wait_s`` before the deadline and finishes with ``time.sleep``
(clock_nanosleep: ~0.1 ms late). That last part blocks the event loop, at most
``precise_wait_s`` per call: other tasks are served up to that much later, never
skipped; it sleeps, it does not spin (docs/BENCHMARKS.md "Daemon" measures both).
The default is 0 (all asyncio), which is what the simulator runs: its physics
catches up to ``now()`` in batches, so a late wake-up changes nothing it computes.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Protocol

PRECISE_WAIT_S = 1.5e-3  # the daemon's: real seconds before a deadline at which asyncio hands over
MAX_PRECISE_WAIT_S = 5e-3  # the most a precise wait may block the event loop [real s]


class Clock(Protocol):
    """What the daemon and the simulator need from a clock."""

    @property
    def speedup(self) -> float:
        """Clock seconds per real second (1.0 = real time)."""
        ...

    def now(self) -> float:
        """Current clock time [s] (monotonic, scaled by any speedup)."""
        ...

    async def sleep_until(self, t: float) -> None:
        """Return at (or as soon as possible after) clock time ``t`` [s]."""
        ...


class ScaledClock:
    """``time.monotonic()`` since creation, optionally running ``speedup`` times faster.

    Args:
        speedup: clock seconds per real second; finite and > 0. 1.0 on a vehicle.
        precise_wait_s: the last part of a wait [real s] done with a blocking
            ``time.sleep`` instead of asyncio (see the module docstring); 0 = all
            asyncio (millisecond-late wake-ups). At most 5 ms.
        monotonic: the underlying real clock [s] (injectable for tests).

    Raises:
        ValueError: speedup is not a finite number > 0, or precise_wait_s is not
            in [0, 0.005].
    """

    def __init__(
        self,
        speedup: float = 1.0,
        *,
        precise_wait_s: float = 0.0,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(speedup) and speedup > 0.0):
            raise ValueError(f"speedup must be a finite number > 0, got {speedup}")
        if not (math.isfinite(precise_wait_s) and 0.0 <= precise_wait_s <= MAX_PRECISE_WAIT_S):
            raise ValueError(f"precise_wait_s must be in [0, 0.005] s, got {precise_wait_s}")
        self._speedup = float(speedup)
        self.precise_wait_s = float(precise_wait_s)
        self._monotonic = monotonic
        self._origin_real_s = monotonic()

    @property
    def speedup(self) -> float:
        """Clock seconds per real second."""
        return self._speedup

    def now(self) -> float:
        """Clock time [s] since this clock was created, scaled by the speedup."""
        return (self._monotonic() - self._origin_real_s) * self._speedup

    def real_seconds(self, clock_s: float) -> float:
        """A clock duration [s] expressed in real seconds."""
        return clock_s / self._speedup

    async def sleep_until(self, t: float) -> None:
        """Sleep until clock time ``t`` [s]; returns at once (after yielding) if it has passed.

        The event loop is blocked for at most ``precise_wait_s`` real seconds.
        """
        real_s = (t - self.now()) / self._speedup
        if real_s > self.precise_wait_s:
            await asyncio.sleep(real_s - self.precise_wait_s)
            real_s = (t - self.now()) / self._speedup
        else:
            await asyncio.sleep(0)  # always yield: other tasks run between ticks
        if real_s > 0.0 and self.precise_wait_s > 0.0:
            time.sleep(min(real_s, self.precise_wait_s))


class FakeClock:
    """A clock for tests: time moves only through :meth:`advance`, :meth:`set` or sleeping.

    ``sleep_until`` jumps straight to the requested time (after yielding once to
    the event loop), so an asyncio pump driven by it runs deterministically and as
    fast as the CPU allows.

    Args:
        start_s: initial time [s].
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = float(start_s)

    @property
    def speedup(self) -> float:
        """Reported as 1.0: a fake clock has no relation to real time."""
        return 1.0

    def now(self) -> float:
        """Current fake time [s]."""
        return self._now_s

    def advance(self, dt_s: float) -> float:
        """Move time forward by ``dt_s`` >= 0 [s]; returns the new time.

        Raises:
            ValueError: ``dt_s`` is negative or NaN (a clock never goes back).
        """
        if not dt_s >= 0.0:
            raise ValueError(f"a clock never goes back; dt_s={dt_s}")
        self._now_s += dt_s
        return self._now_s

    def set(self, t_s: float) -> None:
        """Move time forward to ``t_s`` [s] (no-op if it has passed)."""
        self._now_s = max(self._now_s, t_s)

    async def sleep_until(self, t: float) -> None:
        """Jump to ``t`` [s] if it is in the future, then yield to the loop."""
        self.set(t)
        await asyncio.sleep(0)
