"""The daemon's end of the CAN link: commands out, poses assembled from checked frames.

The frames themselves (the DBC layout, the rolling counter, the CRC-8, what refuses a
value at encode time) are the link layer's, shared with the simulated rover:
:mod:`neurotrack.link.canframe`. :class:`CanCodec` adds what only the receiver of
poses keeps: the command counter it sends, a :class:`CounterCheck` per pose frame,
and the pairing of ``POSE_XY`` with ``POSE_THETA`` by equal counter.

A received pose frame is checked in this order: length, CRC (which also covers
the frame id), counter (a repeat is dropped, a gap is accepted and counted),
finiteness, pairing. Each rejected pose frame counts once in
``counters.poses_rejected`` and once in a named counter of ``counters.extra``:
``malformed_frames``, ``crc_errors``, ``counter_repeats``, ``non_finite`` or
``unpaired_halves``; ``counter_gaps`` counts gaps.
"""

from __future__ import annotations

import math

from neurotrack.geometry import Command, Pose, wrap_angle
from neurotrack.link.canframe import CanLayout, FrameCheckError, ProtectedFrame, load_frames
from neurotrack.link.e2e import COUNTER_MODULO, CounterCheck, CounterVerdict

from ..transports.base import TransportCounters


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
        self.frames = load_frames(layout)
        self.pose_xy, self.pose_theta, self.command = (
            self.frames.pose_xy, self.frames.pose_theta, self.frames.command)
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
            CanEncodeError: v or w is not finite or outside the DBC range (the
                counter is not used up).
        """
        data = self.frames.encode_command(cmd, self._tx_counter)
        self._tx_counter = (self._tx_counter + 1) % COUNTER_MODULO
        return data

    def encode_pose(
        self, pose: Pose, counter: int, extra: dict[str, float] | None = None
    ) -> tuple[bytes, bytes]:
        """Both pose frames with the same counter: a rover's view, for tests and tools.

        Raises:
            CanEncodeError: a value is not finite or outside its DBC range.
        """
        return self.frames.encode_pose(pose, counter, extra)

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
            pose = self.frames.pose_from(xy, th)
            return Pose(pose.x, pose.y, wrap_angle(pose.theta))
        if frame.frame_id in self._pending:
            self._reject("unpaired_halves")
        self._pending[frame.frame_id] = (counter, values, now_s)
        return None
