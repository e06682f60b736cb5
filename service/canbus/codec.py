"""The CAN codec of the daemon: DBC frames protected by a rolling counter and a CRC-8.

:class:`CanLayout` names the frames and signals (defaults: ``deploy/rover.dbc``);
:func:`load_layout` checks them against the DBC and lists every problem with
the setting it belongs to. :class:`ProtectedFrame` encodes one frame with its
counter and CRC (:mod:`neurotrack.e2e`) and verifies received ones;
:class:`CanCodec` encodes velocity commands and assembles poses from the two
pose frames, which carry the same counter.

Values outside a signal's DBC range are refused at encode time, never wrapped.
A received pose frame is checked in this order: length, CRC (which also covers
the frame id), counter (a repeat is dropped, a gap is accepted and counted),
finiteness, pairing. Each rejected pose frame counts once in
``counters.poses_rejected`` and once in a named counter of ``counters.extra``:
``malformed_frames``, ``crc_errors``, ``counter_repeats``, ``non_finite`` or
``unpaired_halves``; ``counter_gaps`` counts gaps.
"""

from __future__ import annotations

import importlib.resources
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import cantools
from cantools.database import Database, Message, Signal
from cantools.database.errors import DecodeError, EncodeError
from cantools.database.errors import Error as DbcError

from neurotrack.canlayout import CanSignalNames
from neurotrack.e2e import COUNTER_MODULO, CounterCheck, CounterVerdict, frame_crc
from neurotrack.geometry import Command, Pose, wrap_angle

from ..transports.base import TransportCounters

# The default layout ships inside the package (deploy/rover.dbc links to it), so a plain
# pip install finds it; the config names another file for other hardware.
DEFAULT_DBC_PATH: Final = Path(
    str(importlib.resources.files("neurotrack").joinpath("data", "rover.dbc"))
)
_CLASSIC_CAN_MAX_BYTES = 8


class CanLayoutError(ValueError):
    """The DBC does not carry the configured frames or signals.

    Attributes:
        problems: ``(setting, message)`` pairs, one per thing wrong, in order found.
    """

    def __init__(self, dbc_path: str, problems: list[tuple[str, str]]) -> None:
        self.problems = tuple(problems)
        lines = "\n".join(f"  {key}: {msg}" for key, msg in self.problems)
        super().__init__(f"CAN layout does not match {dbc_path}:\n{lines}")


@dataclass(frozen=True, slots=True)
class CanLayout(CanSignalNames):
    """The frame and signal names (:class:`CanSignalNames`) and the DBC that defines them.

    Attributes:
        dbc_path: the DBC file (default: the packaged ``rover.dbc``).
    """

    dbc_path: str = str(DEFAULT_DBC_PATH)


class FrameCheckError(Exception):
    """A received frame failed a check; ``reason`` names the counter it bumps."""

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
    return (
        signal.length == 4
        and not signal.is_signed
        and not signal.is_float
        and signal.scale == 1
        and signal.offset == 0
    )


class ProtectedFrame:
    """One DBC message protected by a rolling counter and a CRC byte.

    Args:
        message: the cantools message.
        counter_signal: name of its 4-bit counter signal (already validated).
        crc_signal: name of its CRC signal (already validated to be a whole byte).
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

    def encode(self, values: dict[str, float], counter: int) -> bytes:
        """Encode signal values with ``counter`` and the CRC filled in.

        Raises:
            ValueError: a value is outside its DBC range (never silently wrapped),
                not finite, or a signal is missing.
        """
        bad = [name for name, value in values.items() if not math.isfinite(value)]
        if bad:
            raise ValueError(f"cannot encode {self.name}: non-finite {', '.join(bad)}")
        signals = {**values, self.counter_signal: counter, self.crc_signal: 0}
        try:
            data = bytearray(self.message.encode(signals, strict=True))
        except (EncodeError, KeyError) as exc:
            raise ValueError(f"cannot encode {self.name}: {exc}") from exc
        data[self.crc_index] = frame_crc(self.frame_id, bytes(data), self.crc_index)
        return bytes(data)

    def verify(self, data: bytes) -> tuple[int, dict[str, float]]:
        """Check a received payload's length and CRC; returns (counter, signal values).

        Raises:
            FrameCheckError: ``malformed_frames`` or ``crc_errors``.
        """
        if len(data) != self.length:
            detail = f"{self.name}: {len(data)} bytes, not {self.length}"
            raise FrameCheckError("malformed_frames", detail)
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
        return int(values.pop(self.counter_signal)), values


# role -> (layout field naming the frame, layout fields naming its value signals)
_ROLES: Final = {
    "pose_xy": ("pose_xy_frame", ("x_signal", "y_signal")),
    "pose_theta": ("pose_theta_frame", ("theta_signal",)),
    "command": ("command_frame", ("v_signal", "w_signal", "enable_signal")),
}


def _signal_problem(layout: CanLayout, key: str, message: Message) -> str | None:
    name = getattr(layout, key)
    signals = {s.name: s for s in message.signals}
    signal = signals.get(name)
    where = f"{message.name}.{name}"
    if signal is None:
        known = ", ".join(sorted(signals))
        return f"signal {name!r} is not in frame {message.name!r} (signals: {known})"
    if key == "crc_signal" and crc_byte_index(signal) is None:
        return (
            f"{where} must be one whole byte (8 bits, byte-aligned, unsigned, unscaled), "
            f"got {signal.length} bits at bit {signal.start}"
        )
    if key == "counter_signal" and not _is_counter(signal):
        return (
            f"{where} must be a 4-bit unsigned unscaled counter (it rolls modulo "
            f"{COUNTER_MODULO}), got {signal.length} bits"
        )
    return None


def _frame_problems(
    db: Database, layout: CanLayout, frame_key: str, signal_keys: tuple[str, ...]
) -> list[tuple[str, str]]:
    frame_name = getattr(layout, frame_key)
    try:
        message = db.get_message_by_name(frame_name)
    except KeyError:
        known = ", ".join(sorted(m.name for m in db.messages)) or "none"
        return [(frame_key, f"frame {frame_name!r} is not in the DBC (frames: {known})")]
    problems: list[tuple[str, str]] = []
    if message.length > _CLASSIC_CAN_MAX_BYTES:
        detail = f"frame {frame_name!r} is {message.length} bytes; classic CAN carries 8"
        problems.append((frame_key, detail))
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


def _distinct_frame_problems(db: Database, layout: CanLayout) -> list[tuple[str, str]]:
    names = [layout.pose_xy_frame, layout.pose_theta_frame, layout.command_frame]
    if len(set(names)) != len(names):
        detail = f"the pose and command frames must be three distinct frames, got {names}"
        return [("command_frame", detail)]
    present = [m for m in db.messages if m.name in names]
    ids = {(m.frame_id, m.is_extended_frame) for m in present}
    if len(present) == len(names) and len(ids) < len(names):
        return [("command_frame", f"frames {names} must have three distinct ids")]
    return []


def load_layout(layout: CanLayout) -> dict[str, ProtectedFrame]:
    """Load the DBC and check that it carries the layout; returns frames by role.

    Returns:
        ``{"pose_xy": ..., "pose_theta": ..., "command": ...}``.

    Raises:
        CanLayoutError: the file cannot be read or parsed, or a frame or signal
            is missing or unfit; every problem is listed with its setting name.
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
    return {
        role: ProtectedFrame(
            db.get_message_by_name(getattr(layout, frame_key)),
            layout.counter_signal,
            layout.crc_signal,
        )
        for role, (frame_key, _) in _ROLES.items()
    }


class CanCodec:
    """Encodes commands and decodes poses per a :class:`CanLayout` (counters checked here).

    Args:
        layout: frame and signal names; validated against the DBC.
        counters: where rejections and gaps are counted.
        pair_window_s: the longest time [s] between the two halves of one pose.

    Raises:
        CanLayoutError: the DBC does not carry the layout.
    """

    def __init__(
        self, layout: CanLayout, counters: TransportCounters, pair_window_s: float = 0.2
    ) -> None:
        if not (math.isfinite(pair_window_s) and pair_window_s > 0.0):
            raise ValueError(f"pair_window_s must be a finite number > 0, got {pair_window_s}")
        self.layout = layout
        self.counters = counters
        self.pair_window_s = pair_window_s
        frames = load_layout(layout)
        self.pose_xy, self.pose_theta, self.command = (
            frames["pose_xy"],
            frames["pose_theta"],
            frames["command"],
        )
        self._rx = {f.frame_id: f for f in (self.pose_xy, self.pose_theta)}
        self._counter_checks = {f.frame_id: CounterCheck() for f in self._rx.values()}
        self._pending: dict[int, tuple[int, dict[str, float], float]] = {}
        self._tx_counter = 0

    @property
    def pose_frame_ids(self) -> tuple[int, int]:
        """The ids of the two pose frames (for bus filters)."""
        return self.pose_xy.frame_id, self.pose_theta.frame_id

    def encode_command(self, cmd: Command) -> bytes:
        """The next command frame's payload: enable = 1 unless ``cmd`` is exactly zero.

        Raises:
            ValueError: v or w is outside the DBC range.
        """
        lay = self.layout
        enable = 0 if (cmd.v == 0.0 and cmd.w == 0.0) else 1
        data = self.command.encode(
            {lay.v_signal: cmd.v, lay.w_signal: cmd.w, lay.enable_signal: enable}, self._tx_counter
        )
        self._tx_counter = (self._tx_counter + 1) % COUNTER_MODULO
        return data

    def encode_pose(
        self, pose: Pose, counter: int, extra: dict[str, float] | None = None
    ) -> tuple[bytes, bytes]:
        """Both pose frames with the same counter: a rover's view, for tests and tools.

        Args:
            pose: the pose (ENU, SI).
            counter: the rolling counter both frames carry.
            extra: values of the frames' other signals (e.g. ``v_mps``); default 0.

        Raises:
            ValueError: a value is outside its DBC range.
        """
        lay = self.layout
        frames = (
            (self.pose_xy, {lay.x_signal: pose.x, lay.y_signal: pose.y}),
            (self.pose_theta, {lay.theta_signal: pose.theta}),
        )
        out = []
        for frame, values in frames:
            others = {name: (extra or {}).get(name, 0.0) for name in self._other_signals(frame)}
            out.append(frame.encode({**others, **values}, counter))
        return out[0], out[1]

    def _other_signals(self, frame: ProtectedFrame) -> list[str]:
        lay = self.layout
        used = {
            lay.x_signal,
            lay.y_signal,
            lay.theta_signal,
            frame.counter_signal,
            frame.crc_signal,
        }
        return [s.name for s in frame.message.signals if s.name not in used]

    def feed(self, frame_id: int, is_extended: bool, data: bytes, now_s: float) -> Pose | None:
        """Check one received frame; returns a pose when it completes a pair.

        Frames of other ids are ignored (a shared bus carries other traffic).
        A rejected pose frame bumps ``poses_rejected`` and its named counter.
        """
        frame = self._rx.get(frame_id)
        if frame is None or is_extended != frame.is_extended:
            return None
        try:
            counter, values = self._check(frame, data)
        except FrameCheckError as exc:
            self._reject(exc.reason)
            return None
        return self._pair(frame, counter, values, now_s)

    def _check(self, frame: ProtectedFrame, data: bytes) -> tuple[int, dict[str, float]]:
        counter, values = frame.verify(data)
        verdict = self._counter_checks[frame.frame_id].check(counter)
        if verdict is CounterVerdict.REPEATED:
            raise FrameCheckError("counter_repeats", f"{frame.name}: counter {counter} repeated")
        if verdict is CounterVerdict.SKIPPED:
            self.counters.bump("counter_gaps")
        if not all(math.isfinite(v) for v in values.values()):
            raise FrameCheckError("non_finite", f"{frame.name}: {values}")
        return counter, values

    def _reject(self, reason: str) -> None:
        self.counters.poses_rejected += 1
        self.counters.bump(reason)

    def _pair(
        self, frame: ProtectedFrame, counter: int, values: dict[str, float], now_s: float
    ) -> Pose | None:
        other_id = self.pose_theta.frame_id if frame is self.pose_xy else self.pose_xy.frame_id
        other = self._pending.get(other_id)
        if other is not None and other[0] == counter and now_s - other[2] <= self.pair_window_s:
            del self._pending[other_id]
            xy, th = (values, other[1]) if frame is self.pose_xy else (other[1], values)
            lay = self.layout
            return Pose(xy[lay.x_signal], xy[lay.y_signal], wrap_angle(th[lay.theta_signal]))
        if frame.frame_id in self._pending:
            self._reject("unpaired_halves")
        self._pending[frame.frame_id] = (counter, values, now_s)
        return None
