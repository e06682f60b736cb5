"""Tracking controllers: the paper's neural tracker and two baselines on one interface.

Every tracker maps (robot pose, desired state, dt) to a velocity command (v, w)::

    tracker = make_tracker("neural", k2=5.0)
    cmd = tracker.step(robot, desired, dt)      # Command(v [m/s], w [rad/s])
    tracker.reset()                             # after a stop: restart from rest

Kinds (``TRACKER_KINDS``):

* ``neural``: eqs 9-11. vc = vs + vd cos(eth), wc = wd + k2 vd eL + k3 vd sin(eth),
  with the shunting neuron vs of eq 9 stepped exactly (``neurotrack.neuron``).
* ``neural_bounded``: eq 10 as ``neural``, and eq 11's correction fed through a second
  shunting neuron, wc = wd + ws, so |wc - wd| <= b_w for any error and period and wc
  does not jump when the error does (:mod:`neurotrack.trackers_bounded`).
* ``backstepping``: eq 26. vc = c1 eD + vd cos(eth), wc = wd + c2 vd eL + c3 vd sin(eth).
* ``pure_pursuit``: a lookahead goal point and the pure-pursuit arc to it (the family
  ArduPilot, PX4 and Nav2 use); see :func:`pure_pursuit_step`.

Timing: the command returned at a step uses the controller state *at* that instant
(vs(t_k), ramp at t_k); the state is then advanced over ``dt``, the period for which
the command will be held. Hence the first command after construction or ``reset()``
is exactly (0, 0) for the neural tracker with tau > 0: no jump from rest.

Start-up ramp: the desired velocities are scaled by r(t) = 1 - exp(-t/tau), t = time
since construction/reset (``tau_s = 0``: r = 1, no ramp). The ramp scales **both** vd
and wd: the paper only speaks of the linear speed, but wd is feedforward of the same
reference motion, and ramping only vd would make the first wc = wd, a jump (1 rad/s
on the paper's circle). All kinds use the same ramp.

Validation: parameters are checked on construction (ValueError naming the gain). The
neural tracker **enforces** B == D (the paper's Lyapunov proof, eqs 13-16, needs it to
cancel the cross term). The proof also assumes vd > 0; every tracker **enforces**
vd >= 0 at each step (a negative desired speed raises ValueError; vd = 0, a stop at
the end of a path, is allowed, and then only the eD loop acts). Non-finite inputs and
dt <= 0 raise ValueError; a command that would overflow raises ValueError; the state
is never changed by a step that raises, so outputs are always finite.

Modules: the interface, checks and ramp in :mod:`neurotrack.trackers_base`, the neural
tracker in :mod:`neurotrack.trackers_neural`, the bounded-turn one in
:mod:`neurotrack.trackers_bounded`, the baselines in
:mod:`neurotrack.trackers_baselines`; this module is the public import path and the
factory.
"""

from __future__ import annotations

from dataclasses import fields

from neurotrack.trackers_base import GainError, Tracker, ramp_factor
from neurotrack.trackers_baselines import (
    BacksteppingParams,
    BacksteppingTracker,
    PurePursuitParams,
    PurePursuitTracker,
    RampState,
    backstepping_law,
    backstepping_step,
    pure_pursuit_law,
    pure_pursuit_step,
)
from neurotrack.trackers_bounded import (
    NeuralBoundedParams,
    NeuralBoundedState,
    NeuralBoundedTracker,
    neural_bounded_law,
    neural_bounded_step,
)
from neurotrack.trackers_neural import (
    NeuralParams,
    NeuralState,
    NeuralTracker,
    neural_law,
    neural_step,
)

__all__ = [
    "TRACKER_KINDS",
    "BacksteppingParams",
    "BacksteppingTracker",
    "GainError",
    "NeuralBoundedParams",
    "NeuralBoundedState",
    "NeuralBoundedTracker",
    "NeuralParams",
    "NeuralState",
    "NeuralTracker",
    "PurePursuitParams",
    "PurePursuitTracker",
    "RampState",
    "Tracker",
    "backstepping_law",
    "backstepping_step",
    "make_tracker",
    "neural_bounded_law",
    "neural_bounded_step",
    "neural_law",
    "neural_step",
    "pure_pursuit_law",
    "pure_pursuit_step",
    "ramp_factor",
    "tracker_gains",
]

TRACKER_KINDS: tuple[str, ...] = ("neural", "neural_bounded", "backstepping", "pure_pursuit")

_KINDS: dict[str, tuple[type, type]] = {
    "neural": (NeuralParams, NeuralTracker),
    "neural_bounded": (NeuralBoundedParams, NeuralBoundedTracker),
    "backstepping": (BacksteppingParams, BacksteppingTracker),
    "pure_pursuit": (PurePursuitParams, PurePursuitTracker),
}


def tracker_gains(kind: str) -> tuple[str, ...]:
    """The gain names ``make_tracker(kind, ...)`` accepts."""
    if kind not in _KINDS:
        raise ValueError(f"unknown tracker kind {kind!r}; valid kinds: {', '.join(TRACKER_KINDS)}")
    return tuple(f.name for f in fields(_KINDS[kind][0]))


def make_tracker(kind: str, **gains: float) -> Tracker:
    """Build a tracker by config string; omitted gains take their defaults.

    Raises:
        ValueError: unknown kind (lists the valid ones), unknown gain (lists the valid
            gains of that kind), or a combination of gains refused.
        GainError: one gain out of range (a ValueError; ``gain`` and ``problem``).
    """
    valid = tracker_gains(kind)
    unknown = sorted(set(gains) - set(valid))
    if unknown:
        raise ValueError(
            f"unknown gain(s) {', '.join(unknown)} for tracker {kind!r}; "
            f"valid gains: {', '.join(valid)}"
        )
    params_cls, tracker_cls = _KINDS[kind]
    try:
        params = params_cls(**gains)
    except GainError as exc:  # one gain: keep it as data for the config's report
        raise GainError(exc.gain, exc.problem, f"tracker {kind!r}: ") from exc
    except ValueError as exc:  # a combination of gains (e.g. b != d)
        raise ValueError(f"tracker {kind!r}: {exc}") from exc
    tracker: Tracker = tracker_cls(params)
    return tracker
