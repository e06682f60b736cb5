"""The last step of a tick: the command that may go on the wire, and the last one that did.

:class:`CommandLimiter` turns the safety state and the tracker's wish into the
command to send, and remembers it (nobody else keeps the last command):

    TRACKING   the tracker's command (zero without one), clamped to the rover's
               limits, its change per tick limited by their accelerations
    STOPPING   the last command ramped toward zero at the stop decelerations
    IDLE, HOLDING  zero

A non-finite command never leaves: it becomes zero and is counted. This is the
line PX4's rover modules draw after the controller (``RoverDifferential.cpp``:
clamp, then slew), here with the state machine's stop folded in.
"""

from __future__ import annotations

import math

from neurotrack.geometry import STOP, Command
from neurotrack.rover import RoverLimits, clamp_command

from .safety import State

_ZERO_EPS = 1e-6  # a ramp this close to zero is zero


def _toward_zero(value: float, step: float) -> float:
    return 0.0 if abs(value) <= step else value - math.copysign(step, value)


class CommandLimiter:
    """The final guard (see the module docstring).

    Args:
        limits: every command is clamped to these; while tracking its change per
            tick is limited by their accelerations.
        stop_decel_mps2: deceleration of a stop [m/s^2] (default: the limits').
        stop_yaw_decel_rad_s2: yaw-rate deceleration of a stop [rad/s^2] (default:
            the limits').
    """

    def __init__(self, limits: RoverLimits, stop_decel_mps2: float | None = None,
                 stop_yaw_decel_rad_s2: float | None = None) -> None:
        self.limits = limits
        self.stop_decel_mps2 = (limits.max_accel_mps2 if stop_decel_mps2 is None
                                else stop_decel_mps2)
        self.stop_yaw_decel_rad_s2 = (limits.max_yaw_accel_rad_s2 if stop_yaw_decel_rad_s2
                                      is None else stop_yaw_decel_rad_s2)
        self._last = STOP
        self.non_finite = 0  # tracker commands that were not finite (sent as zero)

    @property
    def last(self) -> Command:
        """The last command handed out (and sent) [m/s, rad/s]."""
        return self._last

    @property
    def at_rest(self) -> bool:
        """The last command was zero (a stop has ended)."""
        return self._last == STOP

    def rest(self) -> None:
        """Take the vehicle to be at rest already: a stop begun now is over at once (the
        autopilot stopped the rover itself while the loop did not run)."""
        self._last = STOP

    def limit(self, state: State, wanted: Command | None, dt_s: float,
              speed_up_mps2: float | None = None) -> Command:
        """The command for this tick; it becomes :attr:`last`.

        Args:
            state: the safety state after this tick's decision.
            wanted: the tracker's command while TRACKING (None: none this tick).
            dt_s: the tick's control period [s].
            speed_up_mps2: while TRACKING, |v| grows at most this fast [m/s^2] (at most
                the limits' acceleration; None: that). Slowing down keeps the limits'.
        """
        last = self._last
        if state is State.TRACKING:
            wanted = STOP if wanted is None else wanted  # no command yet: slew toward zero
            if wanted.is_finite():
                cmd = self._slew(clamp_command(self.limits, wanted), last, dt_s,
                                 speed_up_mps2)
            else:
                self.non_finite += 1
                cmd = STOP  # never a non-finite value on the wire, not even slewed
        elif state is State.STOPPING:
            cmd = clamp_command(self.limits, self._ramp(last, dt_s))
        else:
            cmd = STOP
        self._last = cmd
        return cmd

    def _ramp(self, last: Command, dt_s: float) -> Command:
        cmd = Command(_toward_zero(last.v, self.stop_decel_mps2 * dt_s),
                      _toward_zero(last.w, self.stop_yaw_decel_rad_s2 * dt_s))
        if abs(cmd.v) < _ZERO_EPS and abs(cmd.w) < _ZERO_EPS:
            return STOP
        return cmd

    def _slew(self, cmd: Command, last: Command, dt_s: float,
              speed_up_mps2: float | None) -> Command:
        accel = self.limits.max_accel_mps2
        dv = accel * dt_s
        du = dv if speed_up_mps2 is None else min(speed_up_mps2, accel) * dt_s
        up = du if last.v >= 0.0 else dv  # |v| grows by du at most, from rest too
        down = du if last.v <= 0.0 else dv
        dw = self.limits.max_yaw_accel_rad_s2 * dt_s
        return Command(min(max(cmd.v, last.v - down), last.v + up),
                       min(max(cmd.w, last.w - dw), last.w + dw))
