"""Tracker gains for N robots: each gain a scalar (shared) or an (N,) array.

Checked like the scalar ``NeuralParams`` / ``NeuralBoundedParams`` /
``BacksteppingParams`` (finite, > 0 or >= 0 where zero is allowed, B = D for the
neural trackers), with the index of the first bad value in the error, and stored
read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from neurotrack.controllers import BacksteppingParams, NeuralBoundedParams, NeuralParams

FloatArray = NDArray[np.float64]


def _gain_array(cls_name: str, name: str, value: ArrayLike, *, positive: bool) -> FloatArray:
    arr = np.array(value, dtype=np.float64)
    if arr.ndim > 1:
        raise ValueError(f"{cls_name}.{name} must be a scalar or a 1-D array, got {arr.shape}")
    bad = ~np.isfinite(arr) | ((arr <= 0.0) if positive else (arr < 0.0))
    if np.any(bad):
        i = int(np.flatnonzero(np.atleast_1d(bad))[0])
        rule = "finite and > 0" if positive else "finite and >= 0"
        raise ValueError(f"{cls_name}.{name}[{i}] must be {rule}, got {np.atleast_1d(arr)[i]!r}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class _BatchGains:
    """Gains for N robots: every field a scalar or an (N,) array, checked like the scalar
    params (finite; > 0, or >= 0 for the fields in ``may_be_zero``) and made read-only."""

    may_be_zero: ClassVar[frozenset[str]] = frozenset()

    def __post_init__(self) -> None:
        for f in fields(self):
            arr = _gain_array(type(self).__name__, f.name, getattr(self, f.name),
                              positive=f.name not in self.may_be_zero)
            object.__setattr__(self, f.name, arr)


def _per_robot(p: object) -> list[FloatArray]:
    """A scalar params dataclass's gains, in field order, as 0-d arrays (same for all)."""
    return [np.asarray(getattr(p, f.name), dtype=np.float64)
            for f in fields(p)]  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class BatchNeuralParams(_BatchGains):
    """Neural-tracker gains, each a scalar or an (N,) array (see ``NeuralParams``)."""

    may_be_zero: ClassVar[frozenset[str]] = frozenset({"a", "tau_s"})
    a: FloatArray
    b: FloatArray
    d: FloatArray
    k2: FloatArray
    k3: FloatArray
    tau_s: FloatArray

    def __post_init__(self) -> None:
        super().__post_init__()
        if np.any(self.b != self.d):
            raise ValueError(
                "BatchNeuralParams: b and d must be equal (the stability proof needs B = D)"
            )

    @classmethod
    def of(cls, p: NeuralParams) -> BatchNeuralParams:
        """The same gains for every robot."""
        return cls(*_per_robot(p))


@dataclass(frozen=True, eq=False)
class BatchNeuralBoundedParams(_BatchGains):
    """Bounded-turn neural gains, each a scalar or an (N,) array (``NeuralBoundedParams``)."""

    may_be_zero: ClassVar[frozenset[str]] = frozenset({"a", "tau_s"})
    a: FloatArray
    b: FloatArray
    d: FloatArray
    k2: FloatArray
    k3: FloatArray
    a_w: FloatArray
    b_w: FloatArray
    tau_s: FloatArray

    def __post_init__(self) -> None:
        super().__post_init__()
        if np.any(self.b != self.d):
            raise ValueError(
                "BatchNeuralBoundedParams: b and d must be equal (the stability proof needs B = D)"
            )

    @classmethod
    def of(cls, p: NeuralBoundedParams) -> BatchNeuralBoundedParams:
        """The same gains for every robot."""
        return cls(*_per_robot(p))


@dataclass(frozen=True, eq=False)
class BatchBacksteppingParams(_BatchGains):
    """Backstepping gains, each a scalar or an (N,) array (see ``BacksteppingParams``)."""

    may_be_zero: ClassVar[frozenset[str]] = frozenset({"tau_s"})
    c1: FloatArray
    c2: FloatArray
    c3: FloatArray
    tau_s: FloatArray

    @classmethod
    def of(cls, p: BacksteppingParams) -> BatchBacksteppingParams:
        """The same gains for every robot."""
        return cls(*_per_robot(p))
