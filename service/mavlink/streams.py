"""Negotiating the autopilot's stream rates, and deciding when to ask for them again.

ArduPilot streams everything at 1 Hz by default, DENIES a SET_MESSAGE_INTERVAL
shorter than its scheduler allows (40 Hz is the fastest at Rover's default
SCHED_LOOP_RATE of 50; ``neurotrack.link.ardupilot.message_interval_result``),
forgets the rates on a reboot, and a ground station (MAVProxy does) may overwrite
them. So the rate we ask for is a wish, not a fact. :class:`StreamRateMonitor`:

* **negotiates**: a stream starts at the configured rate; each DENIED answer moves
  it one rung down :data:`RATE_LADDER_HZ` (40, 25, 20, 10 Hz, those below the
  configured rate) and asks again at once; the first ACCEPTED answer is the
  granted rate, reported once (:class:`StreamGrant`). Denied on every rung, the
  stream stays at the last one and that is reported once too (``granted_hz`` None);
  it is not asked again until :meth:`~StreamRateMonitor.force`. The rung is kept
  across a reboot: the autopilot forgets the rate, not its loop rate.
* **watches**: arrivals are counted over a sliding window on the daemon clock; a
  stream below ``min_fraction`` of its current rung is asked for again (no more
  often than ``rerequest_interval_s`` + one window after the last request).

A plain state machine fed ``note``/``force``/``on_result``/``poll`` with the time,
so it is tested with a fake clock; the transport's pump only forwards its answers.

State of one stream::

    idle --force--> due --poll--> requested --ACCEPTED--> granted (reported once)
                     ^                |                      |
                     |                +--DENIED: next rung --+--(rate < fraction * rung,
                     +------------------------------------------ a window after the
                                                                 request)--> due

``force`` is called on the first heartbeat, when the heartbeat returns after a gap
and when the autopilot's boot time goes backwards.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

#: Where a DENIED stream steps down to, fastest first [Hz]: 40 is ArduPilot's fastest
#: at SCHED_LOOP_RATE 50; 25 and 20 divide a 50 Hz loop evenly; 10 is the slowest
#: rate the daemon's default pose timeout (0.3 s, three periods) still tracks with.
RATE_LADDER_HZ = (40.0, 25.0, 20.0, 10.0)


@dataclass(frozen=True, slots=True)
class StreamGrant:
    """The outcome of negotiating one stream, reported once.

    Attributes:
        msg_id: the message id.
        asked_hz: the configured rate [Hz].
        granted_hz: the rate the autopilot accepted [Hz], or None if it denied every rung.
        denied_hz: the rates it denied on the way, fastest first [Hz].
    """

    msg_id: int
    asked_hz: float
    granted_hz: float | None
    denied_hz: tuple[float, ...]


@dataclass(slots=True)
class _Stream:
    rungs: tuple[float, ...]
    rung: int = 0
    arrivals: deque[float] = field(default_factory=deque)
    last_request_s: float | None = None
    due: bool = False
    granted_hz: float | None = None
    reported: tuple[float | None, int] | None = None  # (granted, rung) last reported

    @property
    def rate_hz(self) -> float:
        return self.rungs[self.rung]


def rate_ladder(asked_hz: float) -> tuple[float, ...]:
    """The rates a stream asked at ``asked_hz`` may try, fastest first."""
    return (asked_hz, *(r for r in RATE_LADDER_HZ if r < asked_hz))


class StreamRateMonitor:
    """Which message streams need a (new) SET_MESSAGE_INTERVAL, and at what rate.

    Args:
        msg_ids: the message ids watched.
        rate_hz: the configured rate, the first one asked for [Hz].
        min_fraction: a stream observed below ``min_fraction`` of its current rate is
            asked for again.
        rerequest_interval_s: minimum time between two requests of a stream [s].
        window_s: averaging window [s]; default ``max(1, 10 / rate_hz)`` at the slowest
            rung (>= 10 samples).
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
        self.asked_hz = rate_hz
        self.min_fraction = min_fraction
        self.rerequest_interval_s = rerequest_interval_s
        rungs = rate_ladder(rate_hz)
        self.window_s = window_s if window_s is not None else max(1.0, 10.0 / rungs[-1])
        self._streams = {msg_id: _Stream(rungs) for msg_id in msg_ids}

    @property
    def rate_hz(self) -> float:
        """The configured rate [Hz] (what is asked first)."""
        return self.asked_hz

    def rate_for(self, msg_id: int) -> float:
        """The rate to ask for ``msg_id`` now [Hz]: its current rung."""
        return self._streams[msg_id].rate_hz

    def granted_hz(self, msg_id: int) -> float | None:
        """The rate the autopilot accepted for ``msg_id`` [Hz], None before (or never)."""
        return self._streams[msg_id].granted_hz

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

    def on_result(self, msg_id: int, accepted: bool) -> StreamGrant | None:
        """The autopilot's answer to our last request for ``msg_id``.

        DENIED moves the stream one rung down and makes it due again at once.
        Returns the negotiation's outcome the first time it is known, and again only
        if it changes (a GCS or a parameter change moved it); else None.
        """
        stream = self._streams.get(msg_id)
        if stream is None:
            return None
        if accepted:
            stream.granted_hz = stream.rate_hz
        elif stream.rung + 1 < len(stream.rungs):
            stream.rung += 1
            stream.due = True
            return None
        else:
            stream.granted_hz = None  # denied on every rung: stay on the last one
        outcome = (stream.granted_hz, stream.rung)
        if outcome == stream.reported:
            return None
        stream.reported = outcome
        denied = stream.rungs[:stream.rung] if accepted else stream.rungs[:stream.rung + 1]
        return StreamGrant(msg_id, self.asked_hz, stream.granted_hz, denied)

    def observed_rate_hz(self, msg_id: int, now: float) -> float:
        """Arrivals per second over the last window [Hz]."""
        stream = self._streams[msg_id]
        self._trim(stream, now)
        return len(stream.arrivals) / self.window_s

    def poll(self, now: float) -> list[int]:
        """The ids to request now (at :meth:`rate_for`); each is then considered
        requested at ``now``."""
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
        if stream.reported == (None, stream.rung):
            return False  # denied on every rung: asking again would only be denied again
        # Judge only a full window that starts after the request has had time to act.
        settle_s = self.rerequest_interval_s + self.window_s
        if now - stream.last_request_s < settle_s:
            return False
        return self.observed_rate_hz(msg_id, now) < self.min_fraction * stream.rate_hz

    def _trim(self, stream: _Stream, now: float) -> None:
        horizon = now - self.window_s
        while stream.arrivals and stream.arrivals[0] <= horizon:
            stream.arrivals.popleft()
