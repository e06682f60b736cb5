"""The fake clock of the unit tier (the scaled one: tests/contract/test_clock.py)."""

from __future__ import annotations

import math

import pytest

from neurotrack.link.clock import FakeClock


async def test_a_fake_clock_jumps_to_the_deadline_when_slept_on() -> None:
    clock = FakeClock(5.0)
    await clock.sleep_until(7.5)
    assert clock.now() == 7.5
    await clock.sleep_until(6.0)  # in the past: no change
    assert clock.now() == 7.5
    assert clock.advance(0.5) == 8.0
    clock.set(1.0)
    assert clock.now() == 8.0
    assert clock.speedup == 1.0


@pytest.mark.parametrize("dt_s", [-0.1, math.nan])
def test_a_fake_clock_never_goes_back(dt_s: float) -> None:
    with pytest.raises(ValueError, match="never goes back"):
        FakeClock().advance(dt_s)
