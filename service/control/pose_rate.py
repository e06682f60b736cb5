"""How fast poses really arrive, and how long the tick may wait for the next one.

The rate the daemon asked the autopilot for is a wish: ArduPilot may grant a
slower one (a DENIED SET_MESSAGE_INTERVAL steps down, :mod:`..mavlink.streams`),
a ground station may change it, a CAN node has its own. :class:`PoseRate`
measures the rate from the stamps of the accepted poses, and :class:`HoldRule`
turns the measured period into the tick's ``hold_after_s``: a pose older than that
(but not yet stale) is not fed to the tracker, whose error would only grow on it.

    hold_after_s = min(max(3 control periods, 2.5 pose periods), pose_timeout_s / 2)

Three control periods: a tick may run between two poses without counting as
waiting. 2.5 pose periods: one pose may be late or lost without a hold. Half the
pose timeout: holding always starts well before the pose is stale and the rover
is stopped. At 40 Hz poses and a 50 Hz loop that is 62.5 ms; at 10 Hz, 150 ms.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


class PoseRate:
    """The arrival rate of accepted poses over a sliding window of their stamps.

    Counting over a window (not averaging gaps) keeps bursts from reading as a fast
    rate: in accelerated SITL poses arrive in bunches, each stamped on arrival.

    Args:
        window_s: the window [s]; a measurement needs at least ``min_samples`` in it.
        min_samples: fewer stamps than this in the window: no measurement.
    """

    def __init__(self, window_s: float = 2.0, min_samples: int = 5) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"window_s must be a finite number > 0, got {window_s}")
        self.window_s = window_s
        self.min_samples = max(2, min_samples)
        self._stamps: deque[float] = deque()

    def note(self, stamp_s: float) -> None:
        """One accepted pose stamped ``stamp_s`` [s] (stamps are non-decreasing)."""
        self._stamps.append(stamp_s)
        horizon = stamp_s - self.window_s
        while self._stamps and self._stamps[0] < horizon:
            self._stamps.popleft()

    def rate_hz(self) -> float | None:
        """Poses per second over the window [Hz], None until it has enough of them."""
        if len(self._stamps) < self.min_samples:
            return None
        span = self._stamps[-1] - self._stamps[0]
        return (len(self._stamps) - 1) / span if span > 0.0 else None

    def period_s(self) -> float | None:
        """1 / :meth:`rate_hz` [s], None while unknown."""
        rate = self.rate_hz()
        return None if rate is None else 1.0 / rate


@dataclass(frozen=True, slots=True)
class HoldRule:
    """``hold_after_s`` from the measured pose period (the module docstring).

    Attributes:
        control_period_s: 1 / loop.rate_hz [s].
        pose_timeout_s: safety.pose_timeout_s [s].
    """

    control_period_s: float
    pose_timeout_s: float

    def hold_after_s(self, pose_period_s: float) -> float:
        """How old a pose may be before the tick holds instead of tracking [s]."""
        return min(max(3.0 * self.control_period_s, 2.5 * pose_period_s),
                   0.5 * self.pose_timeout_s)
