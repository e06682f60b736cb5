"""The simulated CAN rover: pose frames out, velocity-command frames in, per a DBC file.

A rover without an autopilot, as a localisation node plus a motor controller
on one bus: at ``pose_rate_hz`` it publishes the plant's measured pose as
``POSE_XY`` + ``POSE_THETA`` (same rolling counter in both), and it drives the
plant with every valid ``VEL_CMD``. Frames carry a 4-bit rolling counter and a
CRC-8 SAE J1850 over the frame id and payload (:mod:`neurotrack.e2e`); the
layout comes from a DBC file (``deploy/rover.dbc`` by default), read with
cantools. Values outside a signal's DBC range are never wrapped: such a pose is
not sent (``encode_errors``).

Received command frames are checked like the daemon checks poses: a wrong
length or bad CRC (``crc_errors``, ``malformed_frames``) or a repeated counter
(``counter_repeats``) drops the frame; a gap is accepted and counted
(``counter_gaps``). ``enable = 0`` commands a stop. If no valid command arrives
within ``cmd_timeout_s`` the rover commands zero itself and coasts down under
its own acceleration limits (``command_timeouts`` counts each time).

Faults from the plant's schedule: a pose dropout or a reboot silences the pose
frames (and a rebooting rover ignores commands, then comes back armed: a
motor controller has no arming step of its own); link loss drops frames in
both directions; ``corrupt_frames`` flips one seeded bit of an outgoing frame
(in a value, in the counter or in the CRC itself), which the receiver's CRC
check catches every time. A stale or repeated counter under a *valid* CRC
cannot be told from lost frames by the counter alone; the receivers' counter
rules for it are tested on the codecs.

python-can meets the event loop through :class:`can.Notifier` with the loop
(``add_reader`` on the bus's file descriptor where it has one, a reader thread
that only calls ``call_soon_threadsafe`` otherwise), so all state lives on the
loop thread.
"""

from __future__ import annotations

import asyncio
import importlib.resources
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import can
import cantools
from cantools.database import Database, Message
from cantools.database.errors import DecodeError, EncodeError
from cantools.database.errors import Error as DbcError

from neurotrack.canlayout import CanSignalNames
from neurotrack.e2e import COUNTER_MODULO, CounterCheck, CounterVerdict, frame_crc
from neurotrack.geometry import STOP, Command
from neurotrack.link.clock import Clock

from .plant import Measurement, Plant

DEFAULT_DBC_PATH: Final = Path(
    str(importlib.resources.files("neurotrack").joinpath("data", "rover.dbc"))
)


# The rover reads the same names as the daemon. Signals of the pose frames not named
# there (``v_mps``, ``w_rad_s`` in the default DBC) carry the measured forward speed and
# yaw rate if they are called ``v_mps`` / ``w_rad_s``, and 0 otherwise.
CanRoverLayout = CanSignalNames


@dataclass(slots=True)
class CanRoverCounters:
    """What the rover sent, received and dropped (all counts)."""

    poses_sent: int = 0
    frames_lost: int = 0  # dropped by simulated link loss (both directions)
    frames_corrupted: int = 0  # outgoing frames corrupted by the corrupt_frames fault
    encode_errors: int = 0  # poses outside the DBC range, not sent
    send_errors: int = 0  # the bus refused a frame
    commands_accepted: int = 0
    crc_errors: int = 0
    counter_repeats: int = 0
    counter_gaps: int = 0
    malformed_frames: int = 0
    ignored_while_down: int = 0
    command_timeouts: int = 0

    @property
    def commands_rejected(self) -> int:
        """Command frames dropped by a check (CRC, counter, length, values)."""
        return self.crc_errors + self.counter_repeats + self.malformed_frames


class _FrameError(Exception):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class _Frame:
    """One DBC message with its counter signal and whole-byte CRC signal."""

    def __init__(self, message: Message, signals: tuple[str, ...], lay: CanRoverLayout) -> None:
        self.message = message
        names = {s.name: s for s in message.signals}
        missing = [n for n in (*signals, lay.counter_signal, lay.crc_signal) if n not in names]
        if missing:
            known = ", ".join(sorted(names))
            raise ValueError(f"frame {message.name!r} has no signal {missing} (signals: {known})")
        crc = names[lay.crc_signal]
        if crc.length != 8 or crc.start % 8 != (0 if crc.byte_order == "little_endian" else 7):
            where = f"{message.name}.{lay.crc_signal}"
            raise ValueError(
                f"{where} must be one whole byte, got {crc.length} bits at {crc.start}"
            )
        counter = names[lay.counter_signal]
        if counter.length != 4 or counter.is_signed:
            raise ValueError(
                f"{message.name}.{lay.counter_signal} must be a 4-bit unsigned counter"
            )
        self.crc_index = crc.start // 8
        self.counter_signal = lay.counter_signal
        self.crc_signal = lay.crc_signal
        self.frame_id: int = message.frame_id
        self.is_extended: bool = message.is_extended_frame

    def encode(self, values: dict[str, float], counter: int) -> bytes:
        signals = {**values, self.counter_signal: counter, self.crc_signal: 0}
        try:
            data = bytearray(self.message.encode(signals, strict=True))
        except (EncodeError, KeyError) as exc:
            raise ValueError(f"cannot encode {self.message.name}: {exc}") from exc
        data[self.crc_index] = frame_crc(self.frame_id, bytes(data), self.crc_index)
        return bytes(data)

    def verify(self, data: bytes) -> tuple[int, dict[str, float]]:
        if len(data) != self.message.length:
            raise _FrameError("malformed_frames", f"{len(data)} bytes, not {self.message.length}")
        if data[self.crc_index] != frame_crc(self.frame_id, data, self.crc_index):
            raise _FrameError("crc_errors", f"bad CRC on {self.message.name}")
        try:
            decoded = self.message.decode(data, decode_choices=False, scaling=True)
        except DecodeError as exc:
            raise _FrameError("malformed_frames", str(exc)) from exc
        assert isinstance(decoded, dict)
        values = {k: float(v) for k, v in decoded.items()}  # type: ignore[arg-type]
        del values[self.crc_signal]
        return int(values.pop(self.counter_signal)), values

    def other_signals(self, *used: str) -> list[str]:
        skip = {*used, self.counter_signal, self.crc_signal}
        return [s.name for s in self.message.signals if s.name not in skip]


def load_rover_frames(
    dbc_path: str | Path, layout: CanRoverLayout
) -> tuple[_Frame, _Frame, _Frame]:
    """Load the DBC; returns the (pose_xy, pose_theta, command) frames.

    Raises:
        ValueError: the file cannot be loaded, or a frame or signal is missing or
            unfit (the message names the file, the frame and the signal).
    """
    try:
        db = cantools.database.load_file(str(dbc_path), database_format="dbc", strict=True)
    except (OSError, DbcError) as exc:
        raise ValueError(f"cannot load DBC {dbc_path}: {exc}") from exc
    if not isinstance(db, Database):
        raise ValueError(f"{dbc_path} is not a CAN database")
    frames = []
    for frame_name, signals in (
        (layout.pose_xy_frame, (layout.x_signal, layout.y_signal)),
        (layout.pose_theta_frame, (layout.theta_signal,)),
        (layout.command_frame, (layout.v_signal, layout.w_signal, layout.enable_signal)),
    ):
        try:
            frames.append(_Frame(db.get_message_by_name(frame_name), signals, layout))
        except KeyError:
            known = ", ".join(sorted(m.name for m in db.messages))
            raise ValueError(f"DBC {dbc_path}: no frame {frame_name!r} (frames: {known})") from None
        except ValueError as exc:
            raise ValueError(f"DBC {dbc_path}: {exc}") from exc
    return frames[0], frames[1], frames[2]


def open_can_bus(
    interface: str, channel: str, bitrate: int | None = None, net_dir: str = "/sys/class/net"
) -> can.BusABC:
    """Open a python-can bus for the simulator.

    ``udp_multicast`` is refused unless this process's network namespace has
    only a loopback device: on a real network it would put the rover's frames
    on the LAN (run it under ``ip netns exec`` in a private namespace).

    Raises:
        ValueError: udp_multicast outside a private namespace, or the bus cannot be opened.
    """
    if interface == "udp_multicast":
        devices = set(os.listdir(net_dir)) - {"lo"}
        if devices:
            raise ValueError(
                f"refusing udp_multicast with network devices {sorted(devices)} present; "
                "run it only inside a private network namespace (ip netns exec ...)"
            )
    options: dict[str, Any] = {} if bitrate is None else {"bitrate": bitrate}
    try:
        return can.Bus(interface=interface, channel=channel, **options)
    except (can.CanError, OSError, ImportError) as exc:
        raise ValueError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc


class CanRover:
    """The simulated rover's CAN endpoint (see the module docstring).

    Args:
        plant: the simulated rover (armed; a CAN rover has no arming step).
        bus: an open python-can bus; the caller owns it and shuts it down.
        dbc_path: the DBC with the layout.
        pose_rate_hz: pose publication rate [Hz].
        cmd_timeout_s: stop if no valid command arrives for this long [s, sim time].
        clock: the simulator clock.
        layout: frame and signal names.

    Raises:
        ValueError: bad rate/timeout, or the DBC does not carry the layout.
    """

    def __init__(
        self,
        plant: Plant,
        bus: can.BusABC,
        *,
        dbc_path: str | Path = DEFAULT_DBC_PATH,
        pose_rate_hz: float = 50.0,
        cmd_timeout_s: float = 0.5,
        clock: Clock,
        layout: CanRoverLayout | None = None,
    ) -> None:
        if not (math.isfinite(pose_rate_hz) and 0.0 < pose_rate_hz <= 1000.0):
            raise ValueError(f"pose_rate_hz must be within (0, 1000], got {pose_rate_hz}")
        if not (math.isfinite(cmd_timeout_s) and cmd_timeout_s > 0.0):
            raise ValueError(f"cmd_timeout_s must be a finite number > 0, got {cmd_timeout_s}")
        self.plant = plant
        self.bus = bus
        self.layout = layout or CanRoverLayout()
        self.pose_xy, self.pose_theta, self.command = load_rover_frames(dbc_path, self.layout)
        self.pose_rate_hz = pose_rate_hz
        self.cmd_timeout_s = cmd_timeout_s
        self.clock = clock
        self.counters = CanRoverCounters()
        self._cmd_check = CounterCheck()
        self._tx_counter = 0
        self._last_cmd_s = clock.now()
        self._timed_out = False
        self._was_down = False

    @property
    def timed_out(self) -> bool:
        """True while the command timeout holds the rover stopped."""
        return self._timed_out

    async def run(self) -> None:
        """Publish poses and take commands until cancelled (stops the Notifier on exit)."""
        loop = asyncio.get_running_loop()
        notifier = can.Notifier(self.bus, [self.on_frame], timeout=0.05, loop=loop)
        try:
            period_s = 1.0 / self.pose_rate_hz
            start_s = self.clock.now()
            self._last_cmd_s = start_s
            next_s = start_s
            while True:
                await self.clock.sleep_until(next_s)
                now_s = self.clock.now()
                self.tick(now_s)
                # The next deadline after now: a late wake-up skips periods, never bunches.
                k = math.floor((now_s - start_s) / period_s + 1e-9) + 1
                next_s = start_s + k * period_s
        finally:
            notifier.stop(timeout=1.0)

    def tick(self, now_s: float) -> None:
        """One pose period: come back from a reboot, check the command timeout, publish."""
        self._after_reboot(now_s)
        self._check_timeout(now_s)
        measurement = self.plant.measure(now_s)
        if measurement is not None:
            self._publish(measurement, now_s)

    def _after_reboot(self, now_s: float) -> None:
        down = self.plant.is_down(now_s)
        if self._was_down and not down:
            self.plant.set_armed(True)
            self._cmd_check.reset()
            self._tx_counter = 0
            self._last_cmd_s = now_s
        self._was_down = down

    def _check_timeout(self, now_s: float) -> None:
        if not self._timed_out and now_s - self._last_cmd_s > self.cmd_timeout_s:
            self._timed_out = True
            self.counters.command_timeouts += 1
            self.plant.command(STOP, now_s)

    def _pose_frames(self, m: Measurement) -> tuple[bytes, bytes]:
        lay = self.layout
        measured = {"v_mps": m.v, "w_rad_s": m.w}
        named = (
            (self.pose_xy, {lay.x_signal: m.pose.x, lay.y_signal: m.pose.y}),
            (self.pose_theta, {lay.theta_signal: m.pose.theta}),
        )
        out = []
        for frame, values in named:
            others = {n: measured.get(n, 0.0) for n in frame.other_signals(*values)}
            out.append(frame.encode({**others, **values}, self._tx_counter))
        return out[0], out[1]

    def _publish(self, m: Measurement, now_s: float) -> None:
        try:
            frames = self._pose_frames(m)
        except ValueError:
            self.counters.encode_errors += 1
            return
        self._tx_counter = (self._tx_counter + 1) % COUNTER_MODULO
        for frame, data in zip((self.pose_xy, self.pose_theta), frames, strict=True):
            if self.plant.drop_message(now_s):
                self.counters.frames_lost += 1
                continue
            corrupt = self.plant.corrupt_frame(now_s)
            self._send(frame, self._corrupt(data) if corrupt else data)
        self.counters.poses_sent += 1

    def _corrupt(self, data: bytes) -> bytes:
        """Flip one seeded bit anywhere in the frame (payload, counter or CRC): a bad CRC."""
        self.counters.frames_corrupted += 1
        bit = self.plant.random_byte_index(8 * len(data))
        out = bytearray(data)
        out[bit // 8] ^= 1 << (bit % 8)
        return bytes(out)

    def _send(self, frame: _Frame, data: bytes) -> None:
        msg = can.Message(
            arbitration_id=frame.frame_id, is_extended_id=frame.is_extended, data=data
        )
        try:
            self.bus.send(msg, timeout=0.01)
        except can.CanError:
            self.counters.send_errors += 1

    def on_frame(self, msg: can.Message) -> None:
        """Handle one received frame (on the loop thread): a valid VEL_CMD drives the plant."""
        frame = self.command
        if msg.arbitration_id != frame.frame_id or msg.is_extended_id != frame.is_extended:
            return
        if msg.is_error_frame or msg.is_remote_frame:
            self.counters.malformed_frames += 1
            return
        now_s = self.clock.now()
        if self.plant.is_down(now_s):
            self.counters.ignored_while_down += 1
            return
        if self.plant.drop_message(now_s):
            self.counters.frames_lost += 1
            return
        cmd = self._decode_command(bytes(msg.data))
        if cmd is not None:
            self._accept(cmd, now_s)

    def _decode_command(self, data: bytes) -> Command | None:
        try:
            counter, values = self.command.verify(data)
        except _FrameError as exc:
            setattr(self.counters, exc.reason, getattr(self.counters, exc.reason) + 1)
            return None
        verdict = self._cmd_check.check(counter)
        if verdict is CounterVerdict.REPEATED:
            self.counters.counter_repeats += 1
            return None
        if verdict is CounterVerdict.SKIPPED:
            self.counters.counter_gaps += 1
        lay = self.layout
        if values[lay.enable_signal] == 0.0:
            return STOP
        cmd = Command(values[lay.v_signal], values[lay.w_signal])
        if not cmd.is_finite():
            self.counters.malformed_frames += 1
            return None
        return cmd

    def _accept(self, cmd: Command, now_s: float) -> None:
        self.counters.commands_accepted += 1
        self._last_cmd_s = now_s
        self._timed_out = False
        self.plant.command(cmd, now_s)
