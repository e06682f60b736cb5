"""STATUSTEXT reassembly: MAVLink 2 splits texts longer than 50 characters.

A long text arrives as several STATUSTEXT messages from one sender with the same
non-zero ``id`` and ``chunk_seq`` = 0, 1, 2, ...; every chunk but the last fills
all 50 characters, so a chunk shorter than 50 (after its NUL padding is stripped)
ends the text. ``id == 0`` marks a text that fits in one message. ArduPilot, for
example, sends ``"Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IG"`` and then
``"NORE in mask"``: match on the reassembled text, never on a chunk.

A text whose last chunk never arrives (lost datagram, or a text of exactly
50 * n characters from a sender that does not send an empty terminator) is
released by :meth:`StatustextAssembler.poll` after ``timeout_s``; missing chunks
in the middle are shown as ``"..."`` so a partial text is never mistaken for a
whole one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

CHUNK_LEN = 50  # characters in one STATUSTEXT.text
MAX_CHUNKS = 64  # a sender cannot make us hold more than this per text
#: Unfinished texts held at once; a new one beyond this drops the oldest (counted in
#: ``dropped``): chunked texts under ever new ids from many sources cannot fill memory.
MAX_PENDING = 64
GAP = "..."


@dataclass(frozen=True, slots=True)
class Statustext:
    """A whole text.

    Attributes:
        text: the reassembled text.
        severity: MAV_SEVERITY (0 emergency .. 7 debug).
        source: (system id, component id) of the sender.
        complete: False if chunks were missing (they are shown as "...").
    """

    text: str
    severity: int
    source: tuple[int, int]
    complete: bool = True


@dataclass(slots=True)
class _Partial:
    severity: int
    started_s: float
    chunks: dict[int, str] = field(default_factory=dict)


def _clean(text: str | bytes) -> str:
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    return text.split("\x00", 1)[0]


class StatustextAssembler:
    """Joins STATUSTEXT chunks per (sender, id).

    Args:
        timeout_s: how long an unfinished text waits for its last chunk [s].
    """

    def __init__(self, timeout_s: float = 2.0) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.timeout_s = timeout_s
        self._partials: dict[tuple[int, int, int], _Partial] = {}
        self.dropped = 0  # unfinished texts dropped to stay within MAX_PENDING

    def add(
        self,
        source: tuple[int, int],
        severity: int,
        text: str | bytes,
        text_id: int,
        chunk_seq: int,
        now: float,
    ) -> Statustext | None:
        """Feed one STATUSTEXT; returns the whole text once its last chunk is in.

        Args:
            source: (system id, component id) of the sender.
            severity: the message's severity.
            text: the message's ``text`` field (NUL padding allowed).
            text_id: the message's ``id`` (0 = not chunked).
            chunk_seq: the message's ``chunk_seq``.
            now: clock time [s], for the timeout.
        """
        chunk = _clean(text)
        if text_id == 0:
            return Statustext(chunk, severity, source)
        if not 0 <= chunk_seq < MAX_CHUNKS:
            return None  # no real text is this long; do not let a sender grow our memory
        key = (source[0], source[1], text_id)
        partial = self._partials.get(key)
        if partial is None or chunk_seq in partial.chunks:
            # a new text, or the same id reused for the next text: start over
            partial = _Partial(severity, now)
            self._partials.pop(key, None)
            while len(self._partials) >= MAX_PENDING:
                del self._partials[next(iter(self._partials))]
                self.dropped += 1
            self._partials[key] = partial
        partial.chunks[chunk_seq] = chunk
        if len(chunk) < CHUNK_LEN or len(partial.chunks) >= MAX_CHUNKS:
            del self._partials[key]
            return _join(partial, source)
        return None

    def poll(self, now: float) -> list[Statustext]:
        """Release texts whose last chunk did not arrive within ``timeout_s``."""
        expired = [k for k, p in self._partials.items() if now - p.started_s >= self.timeout_s]
        out = []
        for key in expired:
            partial = self._partials.pop(key)
            text = _join(partial, (key[0], key[1]))
            out.append(Statustext(text.text + GAP, text.severity, text.source, complete=False))
        return out

    @property
    def pending(self) -> int:
        """Number of texts waiting for more chunks."""
        return len(self._partials)


def _join(partial: _Partial, source: tuple[int, int]) -> Statustext:
    last = max(partial.chunks)
    pieces = [partial.chunks.get(seq, GAP) for seq in range(last + 1)]
    complete = len(partial.chunks) == last + 1
    return Statustext("".join(pieces), partial.severity, source, complete=complete)
