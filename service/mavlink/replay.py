"""MAVLink 2 signature checks in the right order, with one replay window per key.

pymavlink's ``MAVLink.check_signature`` records a stream's timestamp *before* it
verifies the signature: 256 wrong-key frames with timestamp 2^48 - 1, one per link
id, claiming the autopilot's sysid/compid, made every later correctly signed frame
from it look like a replay (issue 10, finding 2). It also keeps one window per
link, so a frame captured on one link is accepted when replayed on another, and
nothing survives a restart, so a capture replayed after one is a "new stream"
accepted for 60 s (finding 3).

:class:`ReplayWindow` does what the MAVLink signing specification describes:

1. the signature (SHA-256 of key + frame, first 6 bytes) is checked first; a frame
   that fails changes nothing;
2. a known stream (link id, sysid, compid) must move its timestamp forward;
3. a new stream is accepted if its timestamp is no more than one minute behind our
   own (the spec's rule), and then becomes known;
4. our own timestamp is the largest of the wall clock, every accepted timestamp and
   what we have sent, never going back.

One window serves every link that uses the same key (:func:`window_for`), so a
frame accepted on one link is a replay on all of them. :meth:`ReplayWindow.save`
and :meth:`ReplayWindow.load` persist our timestamp and the known streams (the spec
asks for the timestamp to be stored at least every minute and at shutdown); after
a restart every stream heard before it is still known, so nothing captured before
the restart is accepted again. The table holds at most ``MAX_STREAMS`` streams,
least recently heard evicted first; only frames with a valid signature create
streams, so only holders of the key can fill it.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_STREAMS", "NEW_STREAM_WINDOW", "ReplayWindow", "signing_timestamp", "window_for",
    "write_snapshot",
]

SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch
NEW_STREAM_WINDOW = 6_000_000  # one minute in 10 us units (the spec's rule for a new stream)
MAX_STREAMS = 1024
_MAX_FILE_BYTES = 256 * 1024
_SIGN = struct.Struct("<IH")

Stream = tuple[int, int, int]  # (link id, sysid, compid)


def signing_timestamp(wall_s: float) -> int:
    """A signing timestamp: 10 us units since 2015-01-01 (0 before it)."""
    return int((max(wall_s, SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 1e5)


class ReplayWindow:
    """The replay state of one signing key (see the module docstring).

    Args:
        key: the 32-byte secret.
        wall_clock: seconds since the Unix epoch (``time.time``; a fake in tests).
    """

    def __init__(self, key: bytes, wall_clock: Callable[[], float] = time.time) -> None:
        self.key = bytes(key)
        self._wall = wall_clock
        self._streams: OrderedDict[Stream, int] = OrderedDict()
        self._timestamp = signing_timestamp(wall_clock())
        self.changed = False  # something to save since the last save/load

    @property
    def timestamp(self) -> int:
        """Our timestamp now: never behind the wall clock or anything seen or sent."""
        self._timestamp = max(self._timestamp, signing_timestamp(self._wall()))
        return self._timestamp

    def note_sent(self, timestamp: int) -> None:
        """Record a timestamp we signed a frame with."""
        if timestamp > self._timestamp:
            self._timestamp = timestamp
            self.changed = True

    def verify(self, frame: bytes | bytearray, src_system: int, src_component: int) -> bool:
        """True if ``frame`` (a whole signed MAVLink 2 frame) is authentic and fresh.

        Only a frame whose signature checks out can change the window.
        """
        if len(frame) < 13 + 10:
            return False
        digest = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if digest != bytes(frame[-6:]):
            return False
        link_id = frame[-13]
        low, high = _SIGN.unpack(bytes(frame[-12:-6]))
        stamp = low + (high << 32)
        stream = (link_id, src_system, src_component)
        last = self._streams.get(stream)
        if last is not None:
            if stamp <= last:
                return False
        elif stamp + NEW_STREAM_WINDOW < self.timestamp:
            return False
        self._streams[stream] = stamp
        self._streams.move_to_end(stream)
        while len(self._streams) > MAX_STREAMS:
            self._streams.popitem(last=False)
        self._timestamp = max(self._timestamp, stamp)
        self.changed = True
        return True

    def last_timestamp(self, stream: Stream) -> int | None:
        """The last accepted timestamp of a stream (None if unknown)."""
        return self._streams.get(stream)

    # ------------------------------------------------------------------ persistence

    def snapshot(self) -> dict[str, Any]:
        """What :func:`write_snapshot` stores (take it on the loop, write it anywhere)."""
        self.changed = False
        return {"timestamp": self.timestamp,
                "streams": [[*stream, stamp] for stream, stamp in self._streams.items()]}

    def save(self, path: Path) -> None:
        """Write our timestamp and the known streams (see :func:`write_snapshot`)."""
        write_snapshot(path, self.snapshot())

    def load(self, path: Path) -> bool:
        """Restore what :meth:`save` wrote; False (and nothing changed) if there is no
        usable file (missing, too large, or not what ``save`` writes)."""
        try:
            with open(path, "rb") as f:
                raw = f.read(_MAX_FILE_BYTES + 1)
            if len(raw) > _MAX_FILE_BYTES:
                return False
            data = json.loads(raw)
            stamp = int(data["timestamp"])
            streams = [(int(a), int(b), int(c), int(t)) for a, b, c, t in data["streams"]]
        except (OSError, ValueError, TypeError, KeyError):
            return False
        self._timestamp = max(self._timestamp, stamp)
        for link_id, system, component, last in streams[-MAX_STREAMS:]:
            key = (link_id, system, component)
            self._streams[key] = max(last, self._streams.get(key, 0))
        self.changed = False
        return True


def write_snapshot(path: Path, data: dict[str, Any]) -> None:
    """Write a :meth:`ReplayWindow.snapshot` atomically (temporary file, fsync, rename).

    Raises:
        OSError: the file cannot be written.
    """
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="ascii") as f:
        json.dump(data, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


_WINDOWS: dict[bytes, ReplayWindow] = {}


def window_for(key: bytes) -> ReplayWindow:
    """The process's one replay window for ``key`` (made on first use)."""
    window = _WINDOWS.get(key)
    if window is None:
        window = _WINDOWS[key] = ReplayWindow(key)
    return window
