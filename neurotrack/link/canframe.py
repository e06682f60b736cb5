"""The protected CAN frames both ends encode and check: DBC layout, counter, CRC-8.

A :class:`CanLayout` names the frames and signals (:class:`.canlayout.CanSignalNames`)
and the DBC that defines them (default: the packaged ``rover.dbc``, linked from
``deploy/rover.dbc``). :func:`load_frames` checks the layout against the DBC and
lists every problem with the setting it belongs to (:class:`CanLayoutError`).
:class:`ProtectedFrame` encodes one DBC message with its 4-bit rolling counter and
its CRC-8 SAE J1850 (:mod:`.e2e`) and checks a received payload's length and CRC;
:class:`CanFrames` is the three frames of a layout with what both ends say with
them: a pose as the ``POSE_XY`` + ``POSE_THETA`` pair with one counter, and a
velocity command with its ``enable`` bit.

Encoding refuses, with :class:`CanEncodeError`, any value that is not finite or
lies outside its signal's DBC range or raw bit width: such a value is never clipped
or wrapped into a frame that looks valid. What a receiver does with a checked frame
(counter verdicts, pairing, its own counters) stays with the receiver: the daemon's
``service.canbus.codec`` and the simulated rover's ``sim.can_rover``.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import cantools
from cantools.database import Database, Message, Signal
from cantools.database.errors import DecodeError, EncodeError
from cantools.database.errors import Error as DbcError

from neurotrack.geometry import STOP, Command, Pose

from .canlayout import CanSignalNames
from .e2e import COUNTER_MODULO, frame_crc

# The default layout ships inside the package (deploy/rover.dbc links to it), so a plain
# pip install finds it; a config or --dbc names another file for other hardware.
DEFAULT_DBC_PATH: Final = Path(
    str(importlib.resources.files("neurotrack").joinpath("data", "rover.dbc"))
)
CLASSIC_CAN_MAX_BYTES = 8


@dataclass(frozen=True, slots=True)
class CanLayout(CanSignalNames):
    """The frame and signal names (:class:`CanSignalNames`) and the DBC that defines them.

    Attributes:
        dbc_path: the DBC file (default: the packaged ``rover.dbc``).
    """

    dbc_path: str = str(DEFAULT_DBC_PATH)

    @classmethod
    def from_names(cls, names: CanSignalNames, dbc_path: str | Path | None = None) -> CanLayout:
        """A layout with the names of ``names`` (any CanSignalNames) and a DBC path."""
        values = {f.name: getattr(names, f.name) for f in dataclasses.fields(CanSignalNames)}
        return cls(dbc_path=str(dbc_path or DEFAULT_DBC_PATH), **values)


class CanLayoutError(ValueError):
    """The DBC does not carry the configured frames or signals.

    Attributes:
        problems: ``(setting, message)`` pairs, one per thing wrong, in order found.
    """

    def __init__(self, dbc_path: str, problems: list[tuple[str, str]]) -> None:
        self.problems = tuple(problems)
        lines = "\n".join(f"  {key}: {msg}" for key, msg in self.problems)
        super().__init__(f"CAN layout does not match {dbc_path}:\n{lines}")


class CanEncodeError(ValueError):
    """A value cannot go into a frame: not finite, missing, or outside its signal's range."""


class FrameCheckError(Exception):
    """A received frame failed a check; ``reason`` names the counter it bumps.

    Reasons: ``malformed_frames`` (wrong length, undecodable), ``crc_errors``.
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def crc_byte_index(signal: Signal) -> int | None:
    """The payload byte a signal occupies if it is exactly one whole unscaled byte, else None."""
    if signal.length != 8 or signal.is_signed or signal.is_float:
        return None
    if signal.scale != 1 or signal.offset != 0:
        return None
    aligned = signal.start % 8 == (0 if signal.byte_order == "little_endian" else 7)
    return signal.start // 8 if aligned else None


def _is_counter(signal: Signal) -> bool:
    return (signal.length == 4 and not signal.is_signed and not signal.is_float
            and signal.scale == 1 and signal.offset == 0)


class ProtectedFrame:
    """One DBC message protected by a rolling counter and a CRC byte.

    Args:
        message: the cantools message.
        counter_signal: name of its 4-bit counter signal (already validated).
        crc_signal: name of its CRC signal (already validated to be a whole byte).

    Raises:
        ValueError: the CRC signal is not a whole byte.
    """

    def __init__(self, message: Message, counter_signal: str, crc_signal: str) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.is_extended: bool = message.is_extended_frame
        self.length: int = message.length
        self.counter_signal = counter_signal
        self.crc_signal = crc_signal
        index = crc_byte_index(message.get_signal_by_name(crc_signal))
        if index is None:
            raise ValueError(f"{self.name}.{crc_signal} is not a whole byte")
        self.crc_index = index

    @property
    def value_signals(self) -> list[str]:
        """The frame's signals other than its counter and CRC, in DBC order."""
        skip = {self.counter_signal, self.crc_signal}
        return [s.name for s in self.message.signals if s.name not in skip]

    def encode(self, values: Mapping[str, float], counter: int) -> bytes:
        """Encode signal values with ``counter`` and the CRC filled in.

        Raises:
            CanEncodeError: a value is not finite, outside its DBC range or raw bit
                width (never clipped or wrapped), or a signal is missing or unknown.
        """
        bad = [name for name, value in values.items() if not math.isfinite(value)]
        if bad:
            raise CanEncodeError(f"cannot encode {self.name}: non-finite {', '.join(bad)}")
        if not 0 <= counter < COUNTER_MODULO:
            raise CanEncodeError(f"cannot encode {self.name}: counter {counter} is not 0..15")
        signals = {**values, self.counter_signal: counter, self.crc_signal: 0}
        try:
            data = bytearray(self.message.encode(signals, strict=True))
        except (EncodeError, KeyError, OverflowError, ValueError) as exc:
            raise CanEncodeError(f"cannot encode {self.name}: {exc}") from exc
        data[self.crc_index] = frame_crc(self.frame_id, bytes(data), self.crc_index)
        return bytes(data)

    def verify(self, data: bytes) -> tuple[int, dict[str, float]]:
        """Check a received payload's length and CRC; returns (counter, value signals).

        The values exclude the counter and the CRC signal.

        Raises:
            FrameCheckError: ``malformed_frames`` or ``crc_errors``.
        """
        if len(data) != self.length:
            raise FrameCheckError("malformed_frames",
                                  f"{self.name}: {len(data)} bytes, not {self.length}")
        expected = frame_crc(self.frame_id, data, self.crc_index)
        if data[self.crc_index] != expected:
            detail = f"{self.name}: CRC 0x{data[self.crc_index]:02x}, expected 0x{expected:02x}"
            raise FrameCheckError("crc_errors", detail)
        try:
            decoded = self.message.decode(data, decode_choices=False, scaling=True)
        except DecodeError as exc:
            raise FrameCheckError("malformed_frames", f"{self.name}: {exc}") from exc
        assert isinstance(decoded, dict)
        values = {name: float(value) for name, value in decoded.items()}  # type: ignore[arg-type]
        del values[self.crc_signal]
        return int(values.pop(self.counter_signal)), values


# role -> (layout field naming the frame, layout fields naming its value signals)
_ROLES: Final = {
    "pose_xy": ("pose_xy_frame", ("x_signal", "y_signal")),
    "pose_theta": ("pose_theta_frame", ("theta_signal",)),
    "command": ("command_frame", ("v_signal", "w_signal", "enable_signal")),
}


def _signal_problem(layout: CanSignalNames, key: str, message: Message) -> str | None:
    name = getattr(layout, key)
    signals = {s.name: s for s in message.signals}
    signal = signals.get(name)
    where = f"{message.name}.{name}"
    if signal is None:
        known = ", ".join(sorted(signals))
        return f"signal {name!r} is not in frame {message.name!r} (signals: {known})"
    if key == "crc_signal" and crc_byte_index(signal) is None:
        return (f"{where} must be one whole byte (8 bits, byte-aligned, unsigned, unscaled), "
                f"got {signal.length} bits at bit {signal.start}")
    if key == "counter_signal" and not _is_counter(signal):
        return (f"{where} must be a 4-bit unsigned unscaled counter (it rolls modulo "
                f"{COUNTER_MODULO}), got {signal.length} bits")
    return None


def _frame_problems(db: Database, layout: CanSignalNames, frame_key: str,
                    signal_keys: tuple[str, ...]) -> list[tuple[str, str]]:
    frame_name = getattr(layout, frame_key)
    try:
        message = db.get_message_by_name(frame_name)
    except KeyError:
        known = ", ".join(sorted(m.name for m in db.messages)) or "none"
        return [(frame_key, f"frame {frame_name!r} is not in the DBC (frames: {known})")]
    problems: list[tuple[str, str]] = []
    if message.length > CLASSIC_CAN_MAX_BYTES:
        problems.append((frame_key, f"frame {frame_name!r} is {message.length} bytes; "
                                    f"classic CAN carries {CLASSIC_CAN_MAX_BYTES}"))
    for key in (*signal_keys, "counter_signal", "crc_signal"):
        problem = _signal_problem(layout, key, message)
        if problem is not None:
            problems.append((key, problem))
    return problems


def _load_dbc(path: str) -> Database:
    try:
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
    except (OSError, DbcError) as exc:
        raise CanLayoutError(path, [("dbc_path", f"cannot load: {exc}")]) from exc
    if not isinstance(db, Database):
        raise CanLayoutError(path, [("dbc_path", "not a CAN database")])
    return db


def _distinct_frame_problems(db: Database, layout: CanSignalNames) -> list[tuple[str, str]]:
    names = [layout.pose_xy_frame, layout.pose_theta_frame, layout.command_frame]
    if len(set(names)) != len(names):
        detail = f"the pose and command frames must be three distinct frames, got {names}"
        return [("command_frame", detail)]
    present = [m for m in db.messages if m.name in names]
    ids = {(m.frame_id, m.is_extended_frame) for m in present}
    if len(present) == len(names) and len(ids) < len(names):
        return [("command_frame", f"frames {names} must have three distinct ids")]
    return []


def load_frames(layout: CanLayout) -> CanFrames:
    """Load the DBC and check that it carries the layout.

    Raises:
        CanLayoutError: the file cannot be read or parsed, or a frame or signal is
            missing or unfit; every problem is listed with its setting name.
    """
    db = _load_dbc(layout.dbc_path)
    problems = [
        problem
        for frame_key, signal_keys in _ROLES.values()
        for problem in _frame_problems(db, layout, frame_key, signal_keys)
    ]
    problems.extend(_distinct_frame_problems(db, layout))
    if problems:
        raise CanLayoutError(layout.dbc_path, problems)
    frames = {
        role: ProtectedFrame(db.get_message_by_name(getattr(layout, frame_key)),
                             layout.counter_signal, layout.crc_signal)
        for role, (frame_key, _) in _ROLES.items()
    }
    return CanFrames(layout, frames["pose_xy"], frames["pose_theta"], frames["command"])


@dataclass(frozen=True, slots=True)
class CanFrames:
    """The three frames of a checked layout, and the pose and command they carry.

    Build it with :func:`load_frames`.
    """

    layout: CanLayout
    pose_xy: ProtectedFrame
    pose_theta: ProtectedFrame
    command: ProtectedFrame

    def encode_pose(self, pose: Pose, counter: int,
                    extra: Mapping[str, float] | None = None) -> tuple[bytes, bytes]:
        """Both pose frames with the same counter (what a rover sends).

        Args:
            pose: the pose (ENU, SI).
            counter: the rolling counter both frames carry.
            extra: values of the frames' other signals by name (the default DBC's
                ``v_mps``, ``w_rad_s``); a signal not given is 0.

        Raises:
            CanEncodeError: a value is not finite or outside its DBC range.
        """
        lay = self.layout
        named = ((self.pose_xy, {lay.x_signal: pose.x, lay.y_signal: pose.y}),
                 (self.pose_theta, {lay.theta_signal: pose.theta}))
        out = []
        for frame, values in named:
            others = {n: (extra or {}).get(n, 0.0) for n in frame.value_signals
                      if n not in values}
            out.append(frame.encode({**others, **values}, counter))
        return out[0], out[1]

    def encode_command(self, cmd: Command, counter: int) -> bytes:
        """A command frame: enable = 1 unless ``cmd`` is exactly zero (what the daemon sends).

        Raises:
            CanEncodeError: v or w is not finite or outside the DBC range.
        """
        lay = self.layout
        enable = 0 if (cmd.v == 0.0 and cmd.w == 0.0) else 1
        return self.command.encode(
            {lay.v_signal: cmd.v, lay.w_signal: cmd.w, lay.enable_signal: enable}, counter)

    def command_from(self, values: Mapping[str, float]) -> Command:
        """The command a checked command frame's values carry: enable = 0 is a stop."""
        lay = self.layout
        if values[lay.enable_signal] == 0.0:
            return STOP
        return Command(values[lay.v_signal], values[lay.w_signal])

    def pose_from(self, xy: Mapping[str, float], theta: Mapping[str, float]) -> Pose:
        """The pose two checked pose frames' values carry (heading not yet wrapped)."""
        lay = self.layout
        return Pose(xy[lay.x_signal], xy[lay.y_signal], theta[lay.theta_signal])
