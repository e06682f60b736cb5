"""What a batch of controllers sees of the rovers' poses: noise, and a pose rate.

A real companion gets its pose from an autopilot or a localisation node at some rate
(ArduPilot streams LOCAL_POSITION_NED at the rate it is asked for) with some noise;
the daemon holds the last pose between messages. :class:`PoseSensor` models that for
``neurotrack.batch.run_batch``: Gaussian noise on x, y and theta, sampled at
``rate_hz`` and held; the plant and the statistics keep the true pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from neurotrack.batch_rover import BatchRoverState


@dataclass(frozen=True, slots=True)
class PoseSensor:
    """The pose the controllers see: samples at ``rate_hz`` with Gaussian noise, held
    (zero-order) between samples, as the daemon holds its last pose message.

    A sample is taken at the first control instant at or after each sample time
    j / rate_hz; the plant and the statistics use the true pose.

    Attributes:
        noise_xy_m: standard deviation of the noise on x and on y [m], >= 0.
        noise_theta_rad: standard deviation of the noise on theta [rad], >= 0.
        rate_hz: pose rate [Hz], > 0; None: a fresh pose every control period.
        seed: seed of the noise (runs reproduce exactly).
    """

    noise_xy_m: float = 0.0
    noise_theta_rad: float = 0.0
    rate_hz: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("noise_xy_m", "noise_theta_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"PoseSensor.{name} must be finite and >= 0, got {value!r}")
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"PoseSensor.rate_hz must be > 0 Hz or None, got {self.rate_hz!r}")

    @property
    def perfect(self) -> bool:
        """True if the controllers see the true pose every period."""
        return self.rate_hz is None and self.noise_xy_m == 0.0 and self.noise_theta_rad == 0.0

    def sample_index(self, k: int, dt: float) -> int:
        """Index j of the newest pose sample at control step ``k`` (period ``dt`` [s])."""
        if self.rate_hz is None:
            return k
        return math.floor(k * dt * self.rate_hz + 1e-9)

    def measure(self, s: BatchRoverState, rng: np.random.Generator) -> BatchRoverState:
        """A noisy copy of the poses (velocities copied as they are)."""
        n = s.n
        x = s.x + rng.normal(0.0, self.noise_xy_m, n) if self.noise_xy_m else s.x.copy()
        y = s.y + rng.normal(0.0, self.noise_xy_m, n) if self.noise_xy_m else s.y.copy()
        th = s.theta + rng.normal(0.0, self.noise_theta_rad, n) if self.noise_theta_rad \
            else s.theta.copy()
        return BatchRoverState(x, y, th, s.v.copy(), s.w.copy(), np.cos(th), np.sin(th))
