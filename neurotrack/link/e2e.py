"""End-to-end protection of CAN frames: a rolling counter and a CRC-8 (pure).

Every frame of ``deploy/rover.dbc`` carries a 4-bit rolling counter and a CRC-8
SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection;
check value 0x4B for b"123456789"). The CRC covers the frame id as two
little-endian bytes followed by every payload byte except the CRC byte itself,
so a frame with a good CRC on the wrong id is still caught. The daemon and the
simulator both protect and verify frames with this module (through
:mod:`.canframe`), so they cannot disagree. Pure arithmetic; it lives in the link
layer, not the core, because it is a fact of the wire, not control math.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

COUNTER_MODULO = 16


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table(0x1D)


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 of ``data`` (0..255)."""
    crc = 0xFF
    for byte in data:
        crc = _TABLE[crc ^ byte]
    return crc ^ 0xFF


def frame_crc(frame_id: int, payload: bytes, crc_byte_index: int = 7) -> int:
    """The CRC of a frame: over the id (2 bytes, little-endian) and the payload minus its CRC byte.

    Args:
        frame_id: the CAN arbitration id (11-bit standard or 29-bit extended; the
            low 16 bits enter the CRC).
        payload: the frame's data bytes, CRC byte included (its value is ignored).
        crc_byte_index: which payload byte holds the CRC.

    Raises:
        ValueError: if the CRC byte index is outside the payload.
    """
    if not 0 <= crc_byte_index < len(payload):
        raise ValueError(f"CRC byte {crc_byte_index} is outside a {len(payload)}-byte payload")
    covered = payload[:crc_byte_index] + payload[crc_byte_index + 1 :]
    return crc8_sae_j1850((frame_id & 0xFFFF).to_bytes(2, "little") + covered)


class CounterVerdict(enum.Enum):
    """How a received rolling counter relates to the previous one."""

    OK = "ok"  # the expected next value (or the first frame seen)
    REPEATED = "repeated"  # same as the last one: a stuck or replayed sender
    SKIPPED = "skipped"  # frames were lost in between (accepted, counted)


@dataclass(slots=True)
class CounterCheck:
    """Checks one frame id's 4-bit rolling counter.

    A repeated counter means the sender is stuck or a frame was replayed: the
    frame must be dropped. A skipped counter means frames were lost: the frame
    itself is good and is accepted, but the gap is counted.
    """

    last: int | None = None
    repeated: int = 0
    skipped: int = 0

    def check(self, counter: int) -> CounterVerdict:
        """Classify ``counter`` and remember it (unless it is a repeat)."""
        if not 0 <= counter < COUNTER_MODULO:
            raise ValueError(f"counter must be in [0, {COUNTER_MODULO}), got {counter}")
        if self.last is None:
            self.last = counter
            return CounterVerdict.OK
        if counter == self.last:
            self.repeated += 1
            return CounterVerdict.REPEATED
        expected = (self.last + 1) % COUNTER_MODULO
        self.last = counter
        if counter == expected:
            return CounterVerdict.OK
        self.skipped += 1
        return CounterVerdict.SKIPPED

    def reset(self) -> None:
        """Forget the last counter (after a bus restart)."""
        self.last = None
