"""An event loop on virtual time, for in-process tests that must not depend on machine load.

:class:`VirtualTimeLoop` is an ordinary ``asyncio`` selector loop whose ``time()``
moves only in two ways:

* **idle waits are skipped**: when nothing is ready and a timer is pending, the loop
  does not sleep; it polls its file descriptors once and jumps to the timer;
* **the loop's own work counts**: the CPU time of the loop's thread
  (``time.thread_time()``), times ``cpu_scale``, is added as it is spent.

So ``asyncio.sleep``, ``asyncio.timeout`` and every clock built on ``loop.time()``
(:class:`LoopClock`) run as fast as the CPU allows, and the time they see is the same
on an idle and on a loaded machine: other processes delay the loop in real time, not
in CPU time. Work in the loop still costs time, so a CPU-heavy call made inside a
control tick (a path built in the tick instead of a worker thread) still makes the
next tick late, as on the rover.

Work in other threads: while a job handed to ``run_in_executor`` (``asyncio.to_thread``)
runs, idle waits are not skipped; the loop waits in real time and counts it
``cpu_scale`` times over, as if the job's time were its own CPU time (ticks go on
meanwhile; that is what a worker thread is for), but never past the next timer.
Skipping instead let loop time race ahead while a job ran: 0.1 real s of a job was
16 s of loop time, so a path build that a loaded machine delayed ran a test past its
loop-time bound. Limits: a *blocking* wait
inside a callback (``time.sleep``, a blocking read) costs no virtual time, and work in
threads the loop is not told of (``Executor.submit``) is still skipped over.

Tests that wait for an outcome under this loop bound the wait in loop time (the
claim) and also in real seconds (:func:`wait_until`), so that a hung test still ends.
"""

from __future__ import annotations

import asyncio
import gc
import selectors
import time
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

T = TypeVar("T")

REAL_LIMIT_S = 60.0  # real seconds any one wait may take, on a loaded machine too


class _IdleSkippingSelector(selectors.DefaultSelector):
    """A selector that, instead of blocking until a timer is due, reports the skip."""

    def __init__(self) -> None:
        super().__init__()
        self.skip: Callable[[float], None] = lambda _s: None
        self.threads_busy: Callable[[], bool] = lambda: False
        self.scale = 1.0

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = super().select(0)
        if ready or timeout == 0:
            return ready
        if self.threads_busy():  # wait in real time, counted as the loop's own CPU time
            began = time.monotonic()
            ready = super().select(None if timeout is None else timeout / self.scale)
            waited = (time.monotonic() - began) * self.scale
            # Never past the next timer: getting the GIL back from the worker can take
            # far longer than the wait on a loaded machine, and that, scaled, once
            # jumped loop time past a pose timeout between two ticks.
            self.skip(waited if timeout is None else min(waited, timeout))
            return ready
        if timeout is None:  # no timer at all: only I/O or another thread can wake us
            return super().select(None)
        self.skip(timeout)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop whose clock is skipped idle time plus its own CPU time.

    Args:
        cpu_scale: virtual seconds per CPU second of the loop's thread (like a
            simulator's speedup, it makes work in the loop count for more).
    """

    def __init__(self, cpu_scale: float = 1.0) -> None:
        selector = _IdleSkippingSelector()
        super().__init__(selector)
        selector.skip = self._skip
        selector.threads_busy = lambda: self._jobs_running > 0
        selector.scale = cpu_scale
        self.cpu_scale = cpu_scale
        self.skipped_s = 0.0
        self._jobs_running = 0
        self._cpu0_s = time.thread_time()

    def _skip(self, seconds: float) -> None:
        self.skipped_s += seconds

    def run_in_executor(  # type: ignore[override]  # (typeshed's TypeVarTuple form)
            self, executor: Any, func: Callable[..., T], *args: Any) -> asyncio.Future[T]:
        """As asyncio's, and idle waits are not skipped until the job is done."""
        future = super().run_in_executor(executor, func, *args)
        self._jobs_running += 1
        future.add_done_callback(self._job_done)
        return future

    def _job_done(self, _future: asyncio.Future[Any]) -> None:
        self._jobs_running -= 1

    def time(self) -> float:
        """Virtual seconds since the loop was made."""
        return self.skipped_s + (time.thread_time() - self._cpu0_s) * self.cpu_scale


class LoopClock:
    """The daemon's ``Clock`` protocol (neurotrack.link.clock) on the running loop's ``time()``."""

    @property
    def speedup(self) -> float:
        """Nominally 1.0: loop time has no fixed ratio to real time (idle waits are skipped)."""
        return 1.0

    def now(self) -> float:
        """Current loop time [s]."""
        return asyncio.get_running_loop().time()

    async def sleep_until(self, t: float) -> None:
        """Sleep until loop time ``t`` [s]; always yields once."""
        await asyncio.sleep(max(0.0, t - self.now()))


def run_virtual(main: Callable[[], Coroutine[Any, Any, T]], cpu_scale: float = 1.0) -> T:
    """Run ``main()`` to completion on a fresh :class:`VirtualTimeLoop`.

    Every object that exists before the run is frozen out of the garbage collector
    (``gc.freeze``) for its duration: a full collection of a long pytest session's heap
    is the loop thread's CPU time (0.7 s for 3 M small objects here), which
    ``cpu_scale`` magnifies into loop time, enough to make a pose stale between two
    ticks. The run's own objects are collected as usual.
    """
    gc.freeze()
    try:
        with asyncio.Runner(loop_factory=lambda: VirtualTimeLoop(cpu_scale)) as runner:
            return runner.run(main())
    finally:
        gc.unfreeze()


async def wait_until(predicate: Callable[[], bool], virtual_s: float | None, what: str,
                     real_s: float = REAL_LIMIT_S) -> None:
    """Poll ``predicate`` every 10 ms of loop time until it holds.

    Fails naming ``what`` after ``virtual_s`` loop seconds (None: no virtual bound; use
    it while a worker thread runs, during which loop time races ahead) or, whatever
    the loop time, after ``real_s`` real seconds, so that a hung test still ends.
    """
    loop = asyncio.get_running_loop()
    began_virtual, began_real = loop.time(), time.monotonic()
    while not predicate():
        if virtual_s is not None and loop.time() - began_virtual > virtual_s:
            raise AssertionError(f"{what}: not within {virtual_s} s of loop time")
        if time.monotonic() - began_real > real_s:
            raise AssertionError(f"{what}: not within {real_s} real seconds")
        await asyncio.sleep(0.01)
