"""The end of a simulator run never rests on one cancellation being delivered.

On virtual time (tests/virtual_time.py): every sleep and the grace period are loop
time, so a busy machine cannot starve the stubborn part between two looks at it.
"""

from __future__ import annotations

import asyncio
import logging

import pytest
from neurotrack.sim.runner import cancel_parts

from tests.virtual_time import run_virtual


async def _swallows_one_cancellation(steps: list[int]) -> None:
    """A part like the pre-7ca5226 vehicle loop: one cancellation is lost, then it goes on."""
    swallowed = False
    for _ in range(1_000_000):
        try:
            await asyncio.sleep(0.001)
        except asyncio.CancelledError:
            if swallowed:
                raise
            swallowed = True
        steps.append(1)


async def _well_behaved() -> None:
    await asyncio.sleep(3600.0)


def test_a_part_that_swallows_its_cancellation_is_cancelled_again_and_named(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def main() -> None:
        steps: list[int] = []
        stubborn = asyncio.create_task(_swallows_one_cancellation(steps), name="mavlink")
        polite = asyncio.create_task(_well_behaved(), name="physics")
        await asyncio.sleep(0.01)
        loop = asyncio.get_running_loop()
        began = loop.time()
        with caplog.at_level(logging.ERROR, logger="neurotrack.sim"):
            await asyncio.wait_for(cancel_parts([polite, stubborn], grace_real_s=0.1), 10.0)
        assert stubborn.cancelled()
        assert polite.cancelled()
        assert loop.time() - began < 0.5  # two grace periods at most, not the 3600 s sleep

    run_virtual(main)
    assert "'mavlink' ignored its cancellation" in caplog.text
    assert "physics" not in caplog.text


def test_one_cancellation_is_not_enough_for_such_a_part() -> None:
    # The premise of the test above: a single cancel leaves it running.
    async def main() -> None:
        steps: list[int] = []
        stubborn = asyncio.create_task(_swallows_one_cancellation(steps))
        await asyncio.sleep(0.01)
        stubborn.cancel()
        await asyncio.sleep(0.05)
        before = len(steps)
        await asyncio.sleep(0.05)
        assert not stubborn.done()
        assert len(steps) > before
        stubborn.cancel()
        with pytest.raises(asyncio.CancelledError):
            await stubborn

    run_virtual(main)


def test_parts_that_already_ended_need_no_cancellation() -> None:
    async def main() -> None:
        done = asyncio.create_task(asyncio.sleep(0))
        await done
        await asyncio.wait_for(cancel_parts([done], grace_real_s=0.1), 5.0)
        assert done.done()
        assert not done.cancelled()

    run_virtual(main)
