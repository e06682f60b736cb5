"""The simulated CAN rover: pose frames out, velocity-command frames in, per a DBC file.

A rover without an autopilot, as a localisation node plus a motor controller
on one bus: at ``pose_rate_hz`` it publishes the plant's measured pose as
``POSE_XY`` + ``POSE_THETA`` (same rolling counter in both), and it drives the
plant with every valid ``VEL_CMD``. Frames carry a 4-bit rolling counter and a
CRC-8 SAE J1850 over the frame id and payload; the layout comes from a DBC file
(``deploy/rover.dbc`` by default), read with cantools. Encoding and checking a
frame are the link layer's (:mod:`neurotrack.link.canframe`), the same code as the
daemon's. A value that is not finite or outside a signal's DBC range is never
clipped or wrapped: such a pose is not sent (``encode_errors``).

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
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from neurotrack.geometry import STOP, Command
from neurotrack.link.canframe import (
    DEFAULT_DBC_PATH,
    CanEncodeError,
    CanLayout,
    FrameCheckError,
    ProtectedFrame,
    load_frames,
)
from neurotrack.link.canlayout import CanSignalNames
from neurotrack.link.clock import Clock
from neurotrack.link.e2e import COUNTER_MODULO, CounterCheck, CounterVerdict

from .plant import Measurement, Plant

# Signals of the pose frames not named in the layout (``v_mps``, ``w_rad_s`` in the
# default DBC) carry the measured forward speed and yaw rate if they are called
# ``v_mps`` / ``w_rad_s``, and 0 otherwise.
MEASURED_SIGNALS = ("v_mps", "w_rad_s")


@dataclass(slots=True)
class CanRoverCounters:
    """What the rover sent, received and dropped (all counts)."""

    poses_sent: int = 0
    frames_lost: int = 0  # dropped by simulated link loss (both directions)
    frames_corrupted: int = 0  # outgoing frames corrupted by the corrupt_frames fault
    encode_errors: int = 0  # poses not finite or outside the DBC range, not sent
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
        layout: frame and signal names (the daemon's config section is one too).

    Raises:
        ValueError: bad rate/timeout; CanLayoutError (a ValueError): the DBC does
            not carry the layout, every problem named with its setting.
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
        layout: CanSignalNames | None = None,
    ) -> None:
        if not (math.isfinite(pose_rate_hz) and 0.0 < pose_rate_hz <= 1000.0):
            raise ValueError(f"pose_rate_hz must be within (0, 1000], got {pose_rate_hz}")
        if not (math.isfinite(cmd_timeout_s) and cmd_timeout_s > 0.0):
            raise ValueError(f"cmd_timeout_s must be a finite number > 0, got {cmd_timeout_s}")
        self.plant = plant
        self.bus = bus
        self.frames = load_frames(CanLayout.from_names(layout or CanSignalNames(), dbc_path))
        self.layout = self.frames.layout
        self.pose_xy, self.pose_theta, self.command = (
            self.frames.pose_xy, self.frames.pose_theta, self.frames.command)
        self.pose_rate_hz = pose_rate_hz
        self.cmd_timeout_s = cmd_timeout_s
        self.clock = clock
        self.counters = CanRoverCounters()
        self._cmd_check = CounterCheck()
        self._tx_counter = 0
        self._frozen: tuple[bytes, bytes] | None = None  # pose frames held by a pose_freeze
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
        measured = dict(zip(MEASURED_SIGNALS, (m.v, m.w), strict=True))
        return self.frames.encode_pose(m.pose, self._tx_counter, measured)

    def _publish(self, m: Measurement, now_s: float) -> None:
        if self.plant.faults.pose_freeze(now_s) and self._frozen is not None:
            frames = self._frozen  # the same frames again, counter and all
        else:
            try:
                frames = self._pose_frames(m)
            except CanEncodeError:
                self.counters.encode_errors += 1
                return
            self._tx_counter = (self._tx_counter + 1) % COUNTER_MODULO
        self._frozen = frames if self.plant.faults.pose_freeze(now_s) else None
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

    def _send(self, frame: ProtectedFrame, data: bytes) -> None:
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
        except FrameCheckError as exc:
            setattr(self.counters, exc.reason, getattr(self.counters, exc.reason) + 1)
            return None
        verdict = self._cmd_check.check(counter)
        if verdict is CounterVerdict.REPEATED:
            self.counters.counter_repeats += 1
            return None
        if verdict is CounterVerdict.SKIPPED:
            self.counters.counter_gaps += 1
        cmd = self.frames.command_from(values)
        if not cmd.is_finite():
            self.counters.malformed_frames += 1
            return None
        return cmd

    def _accept(self, cmd: Command, now_s: float) -> None:
        self.counters.commands_accepted += 1
        self._last_cmd_s = now_s
        self._timed_out = False
        self.plant.command(cmd, now_s)
