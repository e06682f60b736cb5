"""Shared pieces of the MAVLink mission protocol: constants, item encoding, timeouts.

Both ends of a transfer live in this package (the daemon's :mod:`.missions`
server and the CLI's :mod:`.mission_client`), so the rules that must agree
between them are written once, here:

* which frames and commands a rover mission may hold;
* how an item's x/y travel in MISSION_ITEM_INT (degE7 for global frames; for
  MAV_FRAME_LOCAL_NED see :func:`infer_local_scale`);
* how two items are compared after a round trip (at wire precision);
* the timeouts and retry counts of the MAVLink mission guide.

Local-frame scaling in MISSION_ITEM_INT. The MAVLink spec says local x/y are
metres * 1e4; MAVProxy, QGroundControl and ArduPilot's tools send metres * 1e7
(they scale every positional command by 1e7 regardless of frame). No field says
which one a sender used, so the receiver decides per transfer from the largest
magnitude M = max |x|, |y| over the transfer's local items:

    M <= 2_000_000          -> spec scaling 1e4  (extent <= 200 m)
    M >= 10_000_000         -> tool scaling 1e7  (extent >= 1 m)
    in between              -> refused (MAV_MISSION_INVALID_PARAM5_X): ambiguous

The bias is deliberate: reading a 1e7 mission as 1e4 would make the path 1000x
larger (dangerous), reading a 1e4 mission as 1e7 makes it 1000x smaller. Only a
tool-scaled mission whose every point lies within 0.2 m of the origin is read
wrongly, and a rover mission that small is not a real mission. Senders in this
package pick an encoding that reads back unambiguously: the client uploads at
the spec's 1e4 where it can (:func:`choose_local_scale`), the server answers
downloads at the tools' 1e7 where it can (:func:`choose_reply_scale`, so
MAVProxy and QGroundControl display our missions right); both fall back to the
float form (legacy MISSION_ITEM) when no integer scale carries the mission.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MavMessage = Any  # a pymavlink MAVLink_message (pymavlink ships no type hints)

# --- enums, spelled once -----------------------------------------------------------------

MISSION_TYPE_MISSION = mavlink2.MAV_MISSION_TYPE_MISSION  # 0
MISSION_TYPE_ALL = mavlink2.MAV_MISSION_TYPE_ALL  # 255
CMD_NAV_WAYPOINT = mavlink2.MAV_CMD_NAV_WAYPOINT  # 16
CMD_DO_CHANGE_SPEED = mavlink2.MAV_CMD_DO_CHANGE_SPEED  # 178
CMD_DO_SET_MISSION_CURRENT = mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT  # 224

FRAME_GLOBAL = mavlink2.MAV_FRAME_GLOBAL  # 0, absolute altitude
FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED  # 1
FRAME_GLOBAL_RELATIVE_ALT = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3
FRAME_GLOBAL_INT = mavlink2.MAV_FRAME_GLOBAL_INT  # 5
FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6
FRAME_MISSION = mavlink2.MAV_FRAME_MISSION  # 2, "not a position": how QGC sends DO_* items

GLOBAL_FRAMES = frozenset(
    {FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT}
)
LOCAL_FRAMES = frozenset({FRAME_LOCAL_NED})
SUPPORTED_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES
SUPPORTED_COMMANDS = frozenset({CMD_NAV_WAYPOINT, CMD_DO_CHANGE_SPEED})
#: Frames a command without a position (DO_CHANGE_SPEED) may carry: any of ours, or
#: MAV_FRAME_MISSION as QGroundControl sends it.
COMMAND_FRAMES = SUPPORTED_FRAMES | {FRAME_MISSION}

RESULT_ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED  # 0
RESULT_ERROR = mavlink2.MAV_MISSION_ERROR  # 1
RESULT_UNSUPPORTED_FRAME = mavlink2.MAV_MISSION_UNSUPPORTED_FRAME  # 2
RESULT_UNSUPPORTED = mavlink2.MAV_MISSION_UNSUPPORTED  # 3
RESULT_NO_SPACE = mavlink2.MAV_MISSION_NO_SPACE  # 4
RESULT_INVALID_PARAM1 = mavlink2.MAV_MISSION_INVALID_PARAM1  # 6
RESULT_INVALID_PARAM2 = mavlink2.MAV_MISSION_INVALID_PARAM2  # 7
RESULT_INVALID_PARAM5_X = mavlink2.MAV_MISSION_INVALID_PARAM5_X  # 10
RESULT_INVALID_PARAM6_Y = mavlink2.MAV_MISSION_INVALID_PARAM6_Y  # 11
RESULT_INVALID_PARAM7 = mavlink2.MAV_MISSION_INVALID_PARAM7  # 12
RESULT_INVALID_SEQUENCE = mavlink2.MAV_MISSION_INVALID_SEQUENCE  # 13
RESULT_DENIED = mavlink2.MAV_MISSION_DENIED  # 14
RESULT_OPERATION_CANCELLED = mavlink2.MAV_MISSION_OPERATION_CANCELLED  # 15

#: The most items one mission may hold (answered with MAV_MISSION_NO_SPACE beyond).
MAX_ITEMS = 2000
#: The farthest a waypoint may lie from the local origin [m]; farther is refused.
#: The conversion (neurotrack.link.geodesy) is the autopilot's own, so any range is
#: exact in its frame; the limit keeps paths buildable, and no rover mission needs more.
MAX_RANGE_M = 10_000.0

# --- timeouts of the MAVLink mission guide ------------------------------------------------


@dataclass(frozen=True, slots=True)
class TransferTimeouts:
    """Timeouts and retries of one mission transfer (MAVLink mission guide defaults).

    Attributes:
        default_s: wait for a reply to COUNT, REQUEST_LIST, CLEAR_ALL or the last item [s].
        item_s: wait for the next item after requesting one [s].
        retries: how many times a message is re-sent before the transfer is given up.
    """

    default_s: float = 1.5
    item_s: float = 0.25
    retries: int = 5

    def __post_init__(self) -> None:
        for name in ("default_s", "item_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"TransferTimeouts.{name} must be > 0 s, got {value}")
        if self.retries < 0:
            raise ValueError(f"TransferTimeouts.retries must be >= 0, got {self.retries}")


class ReplyLink(Protocol):
    """What a mission endpoint needs from a link: a way to send one message.

    :class:`~neurotrack.service.mavlink.link.MavlinkLink` satisfies it; unit tests
    use a recording fake.
    """

    def send(self, msg: MavMessage) -> None:
        """Send one pymavlink message object, packed with the link's own ids."""


def command_name(command: int) -> str:
    """MAV_CMD number -> its name ("MAV_CMD_DO_JUMP"), or "MAV_CMD(n)" for an unknown one."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD({command})"


def result_name(result: int) -> str:
    """MAV_MISSION_RESULT number -> its name ("MAV_MISSION_DENIED"), or the number."""
    entry = mavlink2.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({result})"


def is_mission_type(value: int) -> bool:
    """True for mission_type MISSION (0): fence and rally are not served."""
    return bool(value == MISSION_TYPE_MISSION)


# --- local scaling ----------------------------------------------------------------------

LOCAL_SCALE_SPEC = 1e4  # MAVLink spec: local x/y in MISSION_ITEM_INT are metres * 1e4
LOCAL_SCALE_TOOLS = 1e7  # MAVProxy / QGroundControl / ArduPilot tools: metres * 1e7
SPEC_MAX_INT = 2_000_000  # largest |x|,|y| read as spec scaling (200 m)
TOOLS_MIN_INT = 10_000_000  # smallest largest-|x|,|y| read as tool scaling (1 m)
_INT32_MAX = 2**31 - 1


class AmbiguousScaleError(ValueError):
    """Local MISSION_ITEM_INT coordinates whose scaling cannot be told apart."""


def infer_local_scale(max_abs_int: int) -> float:
    """The scale [counts per metre] of a transfer's local x/y integers (module docstring).

    Args:
        max_abs_int: the largest |x| or |y| over the transfer's local-frame items.

    Raises:
        AmbiguousScaleError: the magnitude lies between the two readings' ranges.
    """
    if max_abs_int <= SPEC_MAX_INT:
        return LOCAL_SCALE_SPEC
    if max_abs_int >= TOOLS_MIN_INT:
        return LOCAL_SCALE_TOOLS
    raise AmbiguousScaleError(
        f"local x/y of up to {max_abs_int} counts are ambiguous: "
        f"{max_abs_int / LOCAL_SCALE_SPEC:.1f} m at the spec's 1e4 scaling or "
        f"{max_abs_int / LOCAL_SCALE_TOOLS:.3f} m at MAVProxy's 1e7 scaling"
    )


def choose_local_scale(max_abs_m: float) -> float | None:
    """An integer scale that :func:`infer_local_scale` reads back unambiguously.

    Args:
        max_abs_m: the largest |x| or |y| over the local items to send [m].

    Returns:
        1e4 (spec) if the mission fits in 200 m, else 1e7 if it fits in int32
        (up to ~214 m), else None: send the float form (legacy MISSION_ITEM).
    """
    if round(max_abs_m * LOCAL_SCALE_SPEC) <= SPEC_MAX_INT:
        return LOCAL_SCALE_SPEC
    counts = round(max_abs_m * LOCAL_SCALE_TOOLS)
    if TOOLS_MIN_INT <= counts <= _INT32_MAX:
        return LOCAL_SCALE_TOOLS
    return None


def choose_reply_scale(max_abs_m: float) -> float | None:
    """The scale the server sends local items back with: the tools' 1e7 when it reads
    back unambiguously (extent 1 m .. ~214 m), so MAVProxy and QGroundControl show
    them right; else the spec's 1e4 (extent < 1 m); else None (float MISSION_ITEM, also
    for a non-finite extent: the item is refused by its value check, not here)."""
    if not math.isfinite(max_abs_m):
        return None
    counts = round(max_abs_m * LOCAL_SCALE_TOOLS)
    if TOOLS_MIN_INT <= counts <= _INT32_MAX:
        return LOCAL_SCALE_TOOLS
    if counts < TOOLS_MIN_INT:
        return LOCAL_SCALE_SPEC
    return None


def max_abs_local_m(items: Iterable[Any]) -> float:
    """The largest |x| or |y| [m] over the local-frame items (0 if there are none; inf
    if one is not finite, e.g. the unused x of a DO command: no integer scale carries
    it, so :func:`choose_reply_scale` picks the float form)."""
    values = [v for it in items if it.frame in LOCAL_FRAMES for v in (abs(it.x), abs(it.y))]
    if not all(math.isfinite(v) for v in values):
        return math.inf
    return max(values, default=0.0)


def xy_to_int(frame: int, x: float, y: float, local_scale: float) -> tuple[int, int]:
    """Natural x/y (deg for global frames, metres for local) -> MISSION_ITEM_INT x/y."""
    scale = 1e7 if frame in GLOBAL_FRAMES else local_scale
    return round(x * scale), round(y * scale)


def xy_from_int(frame: int, x: int, y: int, local_scale: float) -> tuple[float, float]:
    """MISSION_ITEM_INT x/y -> natural x/y (deg for global frames, metres for local)."""
    scale = 1e7 if frame in GLOBAL_FRAMES else local_scale
    return x / scale, y / scale


def float32(value: float) -> float:
    """``value`` as it survives a float32 field of a MAVLink message (NaN stays NaN)."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def same_float32(a: float, b: float) -> bool:
    """True if two values are equal after a float32 round trip (NaN equals NaN)."""
    fa, fb = float32(a), float32(b)
    return (math.isnan(fa) and math.isnan(fb)) or fa == fb


# --- items ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item as MAVLink carries it, with x/y in natural units.

    Attributes:
        seq: position in the mission, 0-based.
        frame: MAV_FRAME (0, 3, 5, 6 global; 1 MAV_FRAME_LOCAL_NED).
        command: MAV_CMD (16 MAV_CMD_NAV_WAYPOINT is driven to; 178
            MAV_CMD_DO_CHANGE_SPEED sets the speed of the legs after it).
        x: latitude [deg] in a global frame; north [m] in MAV_FRAME_LOCAL_NED.
        y: longitude [deg] in a global frame; east [m] in MAV_FRAME_LOCAL_NED.
        z: altitude [m] (frame's reference) or down [m] (local); unused by a rover.
        param1: NAV_WAYPOINT hold time [s]; DO_CHANGE_SPEED speed type (unused).
        param2: NAV_WAYPOINT acceptance radius [m] (0: the configured
            ``path.arrival_tolerance_m``); DO_CHANGE_SPEED speed [m/s] (-1 no
            change, -2 back to the configured cruise speed).
        param3: NAV_WAYPOINT pass radius [m] (unused, as by ArduPilot Rover).
        param4: NAV_WAYPOINT yaw [deg] (unused; NaN: unchanged).
        current: 1 on the item that is current (QGC WPL files mark home so).
        autocontinue: 1 to continue to the next item.
    """

    seq: int
    frame: int
    command: int
    x: float
    y: float
    z: float = 0.0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    current: int = 0
    autocontinue: int = 1

    @property
    def is_global(self) -> bool:
        """True if x/y are latitude/longitude."""
        return self.frame in GLOBAL_FRAMES

    @property
    def is_home(self) -> bool:
        """True for an ArduPilot-style home item: seq 0, global frame, NAV_WAYPOINT.

        A home item is stored and downloaded like any other, but never driven to.
        """
        return self.seq == 0 and self.is_global and self.command == CMD_NAV_WAYPOINT

    @property
    def is_waypoint(self) -> bool:
        """True for a NAV_WAYPOINT that is driven to (not the home item)."""
        return self.command == CMD_NAV_WAYPOINT and not self.is_home

    def params(self) -> tuple[float, float, float, float]:
        """(param1, param2, param3, param4)."""
        return self.param1, self.param2, self.param3, self.param4

    def to_message(
        self, target_system: int, target_component: int, *, local_scale: float | None
    ) -> MavMessage:
        """This item as MISSION_ITEM_INT, or as MISSION_ITEM when ``local_scale`` is None
        and the item is local (no integer scale carries it unambiguously)."""
        if self.frame in LOCAL_FRAMES and local_scale is None:
            return self.to_float_message(target_system, target_component)
        xi, yi = xy_to_int(self.frame, self.x, self.y, local_scale or LOCAL_SCALE_SPEC)
        return mavlink2.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, *self.params(), xi, yi, self.z, MISSION_TYPE_MISSION,
        )

    def to_float_message(self, target_system: int, target_component: int) -> MavMessage:
        """This item as the deprecated MISSION_ITEM (x/y as float32)."""
        return mavlink2.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, *self.params(), self.x, self.y, self.z, MISSION_TYPE_MISSION,
        )


def raw_item_from_message(msg: MavMessage) -> MissionItem:
    """A MISSION_ITEM or MISSION_ITEM_INT -> an item with x/y exactly as received.

    For MISSION_ITEM_INT the x/y stay integer counts; :func:`decode_items` scales
    them once the whole transfer is known (the local scale depends on all items).
    """
    return MissionItem(
        seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
        x=msg.x, y=msg.y, z=float(msg.z), param1=float(msg.param1), param2=float(msg.param2),
        param3=float(msg.param3), param4=float(msg.param4), current=int(msg.current),
        autocontinue=int(msg.autocontinue),
    )


def decode_items(
    raw: list[MissionItem], int_form: list[bool]
) -> tuple[tuple[MissionItem, ...], float | None]:
    """Scale the x/y of a received transfer into natural units.

    Args:
        raw: items as :func:`raw_item_from_message` made them.
        int_form: per item, True if it arrived as MISSION_ITEM_INT.

    Returns:
        The decoded items and the local scale to send them back with
        (:func:`choose_reply_scale`).

    Raises:
        AmbiguousScaleError: see :func:`infer_local_scale`.
    """
    local_ints = [
        max(abs(int(it.x)), abs(int(it.y)))
        for it, is_int in zip(raw, int_form, strict=True)
        if is_int and it.frame in LOCAL_FRAMES
    ]
    scale = infer_local_scale(max(local_ints)) if local_ints else None
    out = []
    for it, is_int in zip(raw, int_form, strict=True):
        if is_int:
            x, y = xy_from_int(it.frame, int(it.x), int(it.y), scale or LOCAL_SCALE_SPEC)
            out.append(_replace_xy(it, x, y))
        else:
            out.append(it)
    items = tuple(out)
    return items, choose_reply_scale(max_abs_local_m(items))


def _replace_xy(item: MissionItem, x: float, y: float) -> MissionItem:
    return dataclasses.replace(item, x=float(x), y=float(y))


def wire_key(item: MissionItem, local_scale: float | None) -> tuple[object, ...]:
    """What of an item survives the wire, for comparing an upload with its download.

    Global x/y at degE7, local x/y at ``local_scale`` (None: as float32, the
    MISSION_ITEM form), other float fields at float32.
    """
    xi: object
    yi: object
    if local_scale is None and item.frame in LOCAL_FRAMES:
        xi, yi = float32(item.x), float32(item.y)
    else:
        xi, yi = xy_to_int(item.frame, item.x, item.y, local_scale or LOCAL_SCALE_SPEC)
    floats = tuple(
        "nan" if math.isnan(v) else float32(v) for v in (item.z, *item.params())
    )
    return (item.seq, item.frame, item.command, item.current, item.autocontinue, xi, yi, *floats)
