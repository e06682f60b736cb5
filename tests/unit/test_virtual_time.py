"""The test loop on virtual time (tests/virtual_time.py): idle waits skipped, own work counted."""

from __future__ import annotations

import asyncio

from tests.virtual_time import LoopClock, VirtualTimeLoop, run_virtual, wait_until


def test_an_hour_of_sleep_passes_at_once_and_in_order() -> None:
    woke: list[str] = []

    async def sleeper(name: str, delay_s: float) -> None:
        await asyncio.sleep(delay_s)
        woke.append(name)

    async def main() -> float:
        await asyncio.gather(sleeper("hour", 3600.0), sleeper("second", 1.0))
        return asyncio.get_running_loop().time()

    assert run_virtual(main) >= 3600.0  # the test's 120 s timeout shows it was not real time
    assert woke == ["second", "hour"]


def test_work_in_the_loop_costs_loop_time_scaled() -> None:
    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualTimeLoop)
        began = loop.time()
        sum(i * i for i in range(200_000))  # a few ms of CPU
        return loop.time() - began, loop.skipped_s

    spent_s, skipped_s = run_virtual(main, cpu_scale=1000.0)
    assert spent_s > 0.1  # > 0.1 ms of CPU, a thousand times over
    assert skipped_s == 0.0


def test_the_loop_clock_sleeps_until_the_loop_time_asked_for() -> None:
    async def main() -> float:
        clock = LoopClock()
        await clock.sleep_until(clock.now() + 2.5)
        return clock.now()

    assert 2.5 <= run_virtual(main) < 2.6


def test_wait_until_fails_naming_what_after_its_loop_time() -> None:
    async def main() -> str:
        try:
            await wait_until(lambda: False, 5.0, "the impossible")
        except AssertionError as exc:
            return str(exc)
        return "no failure"

    assert run_virtual(main) == "the impossible: not within 5.0 s of loop time"
