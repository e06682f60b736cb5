"""ArduPilot Rover as a companion computer sees it: identities, modes, setpoints, stream rates.

The facts the daemon relies on and the simulator reproduces, in one place
(docs/PROTOCOL_NOTES.md has the sources; every number here was also seen on
ArduPilot's own Rover SITL, /work/shared/ardupilot):

* Identities: the autopilot is sysid 1 / compid 1 (MAV_COMP_ID_AUTOPILOT1); a
  companion computer is compid 191 (MAV_COMP_ID_ONBOARD_COMPUTER).
* Modes: HEARTBEAT.custom_mode, named by pymavlink's ``mavutil.mode_mapping_rover``.
  That table also names LEARNING (2), a mode Rover no longer has: Rover SITL answers
  DO_SET_MODE 2 with MAV_RESULT_FAILED, so it is in :data:`MODE_NAMES` (to name a
  heartbeat) but not in :data:`SELECTABLE_MODES` (what DO_SET_MODE can select).
  INITIALISING (16) is reported during start-up and cannot be selected either.
* GUIDED velocity setpoints: SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED with
  type_mask 1511 (use vx, vy, yaw_rate; vy kept 0); Rover stops if none arrives for
  :data:`GUIDED_TIMEOUT_S`.
* Stream rates: SET_MESSAGE_INTERVAL is DENIED when the interval is too short for
  the scheduler (:func:`message_interval_result`); with Rover's default
  SCHED_LOOP_RATE of 50 Hz the fastest accepted stream is 40 Hz.

Importing this module sets ``MAVLINK20=1`` (unless already set) before it imports
``pymavlink.mavutil``, which picks its dialect at import time: MAVLink 2 for the
whole process, as signing requires.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as _mav

# --- identities ----------------------------------------------------------------------------

AUTOPILOT_SYSTEM = 1
AUTOPILOT_COMPONENT = int(_mav.MAV_COMP_ID_AUTOPILOT1)  # 1
COMPANION_COMPONENT = int(_mav.MAV_COMP_ID_ONBOARD_COMPUTER)  # 191
AUTOPILOT_IDS = (AUTOPILOT_SYSTEM, AUTOPILOT_COMPONENT)

# --- modes ------------------------------------------------------------------------------

#: HEARTBEAT.custom_mode -> name, pymavlink's Rover table (includes LEARNING = 2).
MODE_NAMES: Mapping[int, str] = MappingProxyType(dict(mavutil.mode_mapping_rover))
#: name -> custom_mode.
MODE_NUMBERS: Mapping[str, int] = MappingProxyType({n: k for k, n in MODE_NAMES.items()})
GUIDED = "GUIDED"
GUIDED_MODE = MODE_NUMBERS[GUIDED]  # 15
INITIALISING = "INITIALISING"  # reported while the vehicle starts up; never selectable
#: Modes pymavlink names that Rover 4.x no longer has (DO_SET_MODE 2 -> FAILED on SITL).
RETIRED_MODES = frozenset({"LEARNING"})
#: What DO_SET_MODE can select, in custom_mode order.
SELECTABLE_MODES: tuple[str, ...] = tuple(
    name for _, name in sorted(MODE_NAMES.items())
    if name not in RETIRED_MODES and name != INITIALISING
)
#: Every mode a Rover reports: the selectable ones and INITIALISING.
VEHICLE_MODES: tuple[str, ...] = (*SELECTABLE_MODES, INITIALISING)
ARMED_FLAG = int(_mav.MAV_MODE_FLAG_SAFETY_ARMED)  # HEARTBEAT.base_mode bit 128


def mode_name(custom_mode: int) -> str:
    """The name of a HEARTBEAT custom_mode (``MODE_<n>`` for a number no table names)."""
    return MODE_NAMES.get(custom_mode, f"MODE_{custom_mode}")


# --- GUIDED velocity setpoints -----------------------------------------------------------

SETPOINT_FRAME = int(_mav.MAV_FRAME_BODY_NED)  # 8: forward/right/down, yaw_rate about down
#: type_mask of a (vx, vy, yaw_rate) setpoint: position, vz, acceleration and yaw ignored.
VELOCITY_YAW_RATE_MASK = int(
    _mav.POSITION_TARGET_TYPEMASK_X_IGNORE | _mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_Z_IGNORE | _mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | _mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE | _mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)  # 1511 = 0x05E7
GUIDED_TIMEOUT_S = 3.0  # Rover stops ("target not received last 3secs") after this long
#: What Rover says when it stops for want of a setpoint, verbatim (Rover SITL at upstream
#: 90700977c553; docs/ARDUPILOT.md): whole seconds, no space before "secs".
GUIDED_TIMEOUT_TEXT = f"target not received last {GUIDED_TIMEOUT_S:.0f}secs, stopping"

# --- reboot ------------------------------------------------------------------------------

#: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN param1 that reboots the autopilot.
REBOOT_AUTOPILOT = 1
#: param6 that makes ArduPilot reboot even while armed (otherwise: MAV_RESULT_FAILED);
#: seen on Rover SITL (docs/ARDUPILOT.md).
REBOOT_WHILE_ARMED_MAGIC = 20190226

# --- stream rates ------------------------------------------------------------------------

DEFAULT_STREAM_RATE_HZ = 1.0  # what ArduPilot streams until asked otherwise
SCHED_LOOP_RATE_HZ = 50  # Rover's default main-loop rate (parameter SCHED_LOOP_RATE)
ACCEPTED = int(_mav.MAV_RESULT_ACCEPTED)
DENIED = int(_mav.MAV_RESULT_DENIED)


def min_message_interval_ms(sched_loop_rate_hz: int = SCHED_LOOP_RATE_HZ) -> int:
    """The shortest stream interval ArduPilot accepts [whole ms] at a scheduler rate.

    Seen on Rover SITL (SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED, SCHED_LOOP_RATE
    50, 60, 100, 130, 200 and 400): the requested interval is cut to whole
    milliseconds and refused when shorter than ``1250 // SCHED_LOOP_RATE`` ms, i.e.
    1.25 scheduler periods rounded down to a millisecond: 25 ms at 50 Hz (40 Hz is
    the fastest stream), 12 ms at 100 Hz (83.3 Hz), 6 ms at 200 Hz.

    Raises:
        ValueError: the loop rate is not a positive integer.
    """
    if isinstance(sched_loop_rate_hz, bool) or not isinstance(sched_loop_rate_hz, int) \
            or sched_loop_rate_hz <= 0:
        raise ValueError(f"SCHED_LOOP_RATE must be a positive integer [Hz], got "
                         f"{sched_loop_rate_hz!r}")
    return 1250 // sched_loop_rate_hz


def message_interval_result(interval_us: float,
                            sched_loop_rate_hz: int = SCHED_LOOP_RATE_HZ) -> int:
    """ArduPilot's COMMAND_ACK result for SET_MESSAGE_INTERVAL (param2 = ``interval_us``).

    0 restores the default rate and -1 stops the stream (both ACCEPTED); other
    negative values are DENIED; a positive interval is DENIED when it is shorter
    than :func:`min_message_interval_ms`. As seen on Rover SITL at SCHED_LOOP_RATE
    50: 25000 us ACCEPTED, 24999 us DENIED, 20000 us (50 Hz) DENIED, -2 DENIED.
    A DENIED request also draws the STATUSTEXT "Requested rate for message ID <id>
    too fast. Increase SCHED_LOOP_RATE".

    Raises:
        ValueError: ``interval_us`` is not finite, or a bad loop rate.
    """
    if not math.isfinite(interval_us):
        raise ValueError(f"interval_us must be finite, got {interval_us}")
    minimum_ms = min_message_interval_ms(sched_loop_rate_hz)
    interval = math.trunc(interval_us)  # param2 is a float; ArduPilot takes its integer part
    if interval in (0, -1):
        return ACCEPTED
    if interval < 0:
        return DENIED
    return ACCEPTED if interval // 1000 >= minimum_ms else DENIED


def interval_denied_text(msg_id: int) -> str:
    """The STATUSTEXT that comes with a SET_MESSAGE_INTERVAL DENIED for being too fast."""
    return f"Requested rate for message ID {msg_id} too fast. Increase SCHED_LOOP_RATE"


def fastest_stream_rate_hz(sched_loop_rate_hz: int = SCHED_LOOP_RATE_HZ) -> float:
    """The fastest stream rate [Hz] ArduPilot accepts at a scheduler rate (40 Hz at 50 Hz)."""
    return 1000.0 / min_message_interval_ms(sched_loop_rate_hz)


def interval_us_for(rate_hz: float) -> int:
    """The SET_MESSAGE_INTERVAL param2 [us] that asks for ``rate_hz`` (rounded to 1 us).

    Raises:
        ValueError: the rate is not a finite number > 0.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be a finite number > 0, got {rate_hz}")
    return round(1e6 / rate_hz)


def _pin(value: Any, expected: int, what: str) -> None:
    # The numbers every tool and every document uses; a pymavlink that disagrees is a bug.
    if value != expected:  # pragma: no cover - only a broken pymavlink gets here
        raise ImportError(f"pymavlink gives {what} = {value}, expected {expected}")


_pin(GUIDED_MODE, 15, "Rover GUIDED")
_pin(VELOCITY_YAW_RATE_MASK, 1511, "the velocity + yaw-rate type_mask")
_pin(SETPOINT_FRAME, 8, "MAV_FRAME_BODY_NED")
_pin(COMPANION_COMPONENT, 191, "MAV_COMP_ID_ONBOARD_COMPUTER")


# --- steering kind ----------------------------------------------------------------------
# FRAME_CLASS does not tell a car from a skid (1 on both SITL models); the servo output
# functions do: a car drives a steering servo (SERVOn_FUNCTION 26, GroundSteering), a
# skid rover a left and a right throttle (73 ThrottleLeft, 74 ThrottleRight). Seen on
# ardurover: --model rover SERVO1_FUNCTION 26, SERVO3_FUNCTION 70 (Throttle);
# --model rover-skid 73 and 74 (docs/ARDUPILOT.md, "car or skid, in parameters").

STEERING_PARAMS = ("SERVO1_FUNCTION", "SERVO3_FUNCTION")  # read with PARAM_REQUEST_READ
GROUND_STEERING = 26
THROTTLE_LEFT, THROTTLE_RIGHT = 73, 74
CAR, SKID = "car", "skid"


def steering_from_servo_functions(functions: Mapping[str, float]) -> str | None:
    """``"skid"`` if a servo output is a left or right throttle, ``"car"`` if one is a
    ground-steering servo, None if the functions given say neither (unknown)."""
    values = {round(v) for v in functions.values() if math.isfinite(v)}
    if values & {THROTTLE_LEFT, THROTTLE_RIGHT}:
        return SKID
    if GROUND_STEERING in values:
        return CAR
    return None
