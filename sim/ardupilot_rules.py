"""ArduPilot Rover's rules, as pure functions the simulated vehicle applies.

Checked against ArduPilot's ``Rover/GCS_MAVLink_Rover.cpp``
(``handle_set_position_target_local_ned``), ``Rover/mode_guided.cpp``,
``Rover/defines.h`` and ``libraries/GCS_MAVLink`` (STATUSTEXT chunking, signing);
see docs/PROTOCOL_NOTES.md. Learned from, not copied: the behaviour is
re-expressed here in the simulator's own terms (ENU inside, NED on the wire).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from neurotrack.geometry import wrap_angle

ACC_IGNORE_TEXT = "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask"
ARM_REFUSED_TEXT = "Arm: AHRS: not using configured AHRS type"
FORCE_ARM_MAGIC = 21196
STATUSTEXT_CHUNK = 50

# Rover/defines.h: the *_IGNORE groups are tested with "any bit set".
_POS_IGNORE = 0b11
_VEL_IGNORE = 0b11 << 3
_ACC_IGNORE = 0b11 << 6
_YAW_IGNORE = 1 << 10
_YAW_RATE_IGNORE = 1 << 11
_SETPOINT_FRAMES = {1, 7, 8, 9}  # LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED
_BODY_FRAMES = {8, 9}


def statustext_chunks(text: str) -> list[bytes]:
    """Split a text as ArduPilot does: 50-byte chunks; a full last chunk gets an empty one."""
    raw = text.encode("ascii", "replace")
    if len(raw) <= STATUSTEXT_CHUNK:
        return [raw]
    chunks = [raw[i : i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
    if len(chunks[-1]) == STATUSTEXT_CHUNK:
        chunks.append(b"")
    return chunks


@dataclass(frozen=True, slots=True)
class GuidedTarget:
    """A GUIDED velocity target: speed plus either a turn rate or a heading.

    Attributes:
        speed_mps: signed forward speed [m/s].
        yaw_rate_ned_rad_s: turn rate, positive clockwise [rad/s], or None.
        yaw_ned_rad: heading to hold, clockwise from north [rad], or None.
        t_s: when it was received [s].
    """

    speed_mps: float
    yaw_rate_ned_rad_s: float | None
    yaw_ned_rad: float | None
    t_s: float


def interpret_setpoint(
    msg: Any, yaw_now_ned_rad: float, wp_speed_mps: float, t_s: float
) -> GuidedTarget | str | None:
    """Rover's reading of SET_POSITION_TARGET_LOCAL_NED (GUIDED and origin already checked).

    Returns:
        A target; the STATUSTEXT to send when the message is dropped loudly; or
        None when it is dropped silently (bad frame, nothing usable in the mask).
    """
    if msg.coordinate_frame not in _SETPOINT_FRAMES:
        return None
    mask = msg.type_mask
    pos_ignore = bool(mask & _POS_IGNORE)
    vel_ignore = bool(mask & _VEL_IGNORE)
    yaw_ignore = bool(mask & _YAW_IGNORE)
    rate_ignore = bool(mask & _YAW_RATE_IGNORE)
    if not mask & _ACC_IGNORE:
        return ACC_IGNORE_TEXT
    if not pos_ignore:
        return "SIM: position targets are not simulated; ignored"
    body = msg.coordinate_frame in _BODY_FRAMES
    speed = min(math.hypot(msg.vx, msg.vy), wp_speed_mps)
    heading = math.atan2(msg.vy, msg.vx) + (yaw_now_ned_rad if body else 0.0)
    if not yaw_ignore:
        heading = msg.yaw + (yaw_now_ned_rad if body else 0.0)
    direction = -1.0 if (not vel_ignore and (not yaw_ignore or not rate_ignore) and msg.vx < 0) \
        else 1.0
    if not vel_ignore and yaw_ignore and not rate_ignore:
        return GuidedTarget(direction * speed, msg.yaw_rate, None, t_s)
    if not vel_ignore and rate_ignore:
        return GuidedTarget(direction * speed, None, wrap_angle(heading), t_s)
    if vel_ignore and not yaw_ignore and rate_ignore:
        return GuidedTarget(0.0, None, wrap_angle(heading), t_s)
    if vel_ignore and yaw_ignore and not rate_ignore:
        return GuidedTarget(0.0, msg.yaw_rate, None, t_s)
    return None  # yaw and yaw_rate both given, or nothing usable: Rover does nothing
