"""Watching the autopilot's stream rates and deciding when to ask for them again.

ArduPilot streams everything at 1 Hz by default, forgets SET_MESSAGE_INTERVAL on a
reboot, and a ground station (MAVProxy does) may overwrite the rates we asked for.
So the rate we asked for is a wish, not a fact: :class:`StreamRateMonitor` counts
arrivals over a sliding window on the daemon clock and says which streams to
request again. A plain state machine fed ``note``/``force``/``poll`` with the time,
so it is tested with a fake clock; the transport's pump only forwards its answers.

State of one stream::

    idle --force--> due --poll--> requested --(rate ok)--> requested
                                      |
                                      +--(rerequest + window after the request:
                                          rate < fraction * wanted)--> due

``force`` is called on the first heartbeat, when the heartbeat returns after a gap
and when the autopilot's boot time goes backwards.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field


@dataclass(slots=True)
class _Stream:
    arrivals: deque[float] = field(default_factory=deque)
    last_request_s: float | None = None
    due: bool = False


class StreamRateMonitor:
    """Which message streams need a (new) SET_MESSAGE_INTERVAL.

    Args:
        msg_ids: the message ids watched.
        rate_hz: the rate asked for [Hz].
        min_fraction: a stream observed below ``min_fraction * rate_hz`` is re-requested.
        rerequest_interval_s: minimum time between two requests of a stream [s].
        window_s: averaging window [s]; default ``max(1, 10 / rate_hz)`` (>= 10 samples).
    """

    def __init__(
        self,
        msg_ids: Iterable[int],
        *,
        rate_hz: float,
        min_fraction: float = 0.5,
        rerequest_interval_s: float = 2.0,
        window_s: float | None = None,
    ) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.rate_hz = rate_hz
        self.min_fraction = min_fraction
        self.rerequest_interval_s = rerequest_interval_s
        self.window_s = window_s if window_s is not None else max(1.0, 10.0 / rate_hz)
        self._streams = {msg_id: _Stream() for msg_id in msg_ids}

    def note(self, msg_id: int, now: float) -> None:
        """Record one arrival of ``msg_id`` at clock time ``now`` [s]."""
        stream = self._streams.get(msg_id)
        if stream is None:
            return
        stream.arrivals.append(now)
        self._trim(stream, now)

    def force(self, now: float) -> None:
        """Request every stream at the next poll (link (re)gained, reboot)."""
        del now
        for stream in self._streams.values():
            stream.due = True

    def observed_rate_hz(self, msg_id: int, now: float) -> float:
        """Arrivals per second over the last window [Hz]."""
        stream = self._streams[msg_id]
        self._trim(stream, now)
        return len(stream.arrivals) / self.window_s

    def poll(self, now: float) -> list[int]:
        """The ids to request now; each is then considered requested at ``now``."""
        out = []
        for msg_id, stream in self._streams.items():
            if stream.due or self._too_slow(msg_id, stream, now):
                stream.due = False
                stream.last_request_s = now
                out.append(msg_id)
        return out

    def _too_slow(self, msg_id: int, stream: _Stream, now: float) -> bool:
        if stream.last_request_s is None:
            return False  # not started: the first heartbeat forces the first request
        # Judge only a full window that starts after the request has had time to act.
        settle_s = self.rerequest_interval_s + self.window_s
        if now - stream.last_request_s < settle_s:
            return False
        return self.observed_rate_hz(msg_id, now) < self.min_fraction * self.rate_hz

    def _trim(self, stream: _Stream, now: float) -> None:
        horizon = now - self.window_s
        while stream.arrivals and stream.arrivals[0] <= horizon:
            stream.arrivals.popleft()
