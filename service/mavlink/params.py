"""The MAVLink parameter protocol on the daemon's component (1/191).

What a ground station's parameter editor (QGroundControl, Mission Planner, MAVProxy
``param show`` / ``param set``) does, answered as a component answers it:

* PARAM_REQUEST_LIST (to 1/191, or to every component of system 1): every parameter
  as PARAM_VALUE (MAV_PARAM_TYPE_REAL32, with its index and the count), on the link
  the request came in on;
* PARAM_REQUEST_READ by ``param_index`` (>= 0) or by ``param_id``: that one
  PARAM_VALUE; an unknown one is not answered (the protocol's rule);
* PARAM_SET (to 1/191): the value is handed to ``set`` (which checks it exactly as
  the configuration file is checked, keeps it and applies it at a safe moment). The
  answer is a PARAM_VALUE on every link, as the protocol asks, so every ground
  station sees the value in force: the new one if accepted, the old one if refused,
  and then with a STATUSTEXT (WARNING) on the asking link saying why
  (``LIM_SPEED = 25: limits.max_speed_mps: must be <= 20 m/s, got 25``). An accepted
  one also gets a STATUSTEXT (INFO) saying when it takes effect. A PARAM_SET of a
  name we do not have gets a STATUSTEXT naming it (no PARAM_VALUE: there is none).

Floods cost no ticks: a set is checked as a whole configuration (0.95 ms a set, a
list 0.24 ms, on this machine: ``python benchmarks/bench_params.py``), so PARAM_SET
is taken at most :data:`SET_BURST` at once and
:data:`SET_RATE_HZ` a second, a list at most once per :data:`LIST_INTERVAL_S` per
link and reads at most :data:`READ_RATE_HZ` a second; the rest are dropped and
counted (``dropped``). A ground station that set a value and got no PARAM_VALUE
sends the set again, as QGroundControl and MAVProxy do.

A plain class fed ``handle(msg, link)`` from the link's handlers; the link's
per-message containment (:mod:`.link`) guards it like every other handler.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..parameters import Param, ParamRefusedError, ParamTable

__all__ = ["ParamLink", "ParamServer"]

PARAM_TYPE = mavlink2.MAV_PARAM_TYPE_REAL32  # 9: every value is a float
SET_BURST = 20  # PARAM_SETs taken at once (a ground station loading a parameter file)
SET_RATE_HZ = 10.0  # and then a second
READ_RATE_HZ = 100.0  # PARAM_REQUEST_READs a second (burst as many)
LIST_INTERVAL_S = 1.0  # a PARAM_REQUEST_LIST per link at most this often
SEVERITY_WARNING = mavlink2.MAV_SEVERITY_WARNING
SEVERITY_INFO = mavlink2.MAV_SEVERITY_INFO
_BROADCAST = 0


class ParamLink(Protocol):
    """What the server needs of a link (a :class:`~.link.MavlinkLink`)."""

    @property
    def mav(self) -> Any: ...

    def send(self, msg: Any) -> None: ...


def _param_id(raw: Any) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0].strip()


class TokenBucket:
    """At most ``burst`` at once and ``rate_hz`` a second after that."""

    def __init__(self, burst: float, rate_hz: float, clock: Callable[[], float]) -> None:
        self.burst, self.rate_hz, self._clock = burst, rate_hz, clock
        self._tokens, self._at = burst, clock()

    def take(self) -> bool:
        """True if one more may pass now."""
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate_hz)
        self._at = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


class ParamServer:
    """Serves ``table``'s parameters (see the module docstring).

    Args:
        table: the parameters, in index order.
        value: the value in force of a parameter.
        set: takes a new value; returns when it takes effect, in words, or raises
            :class:`~..parameters.ParamRefusedError` saying why not.
        links: every link (accepted and refused values are announced on all).
        send_text: sends a STATUSTEXT (text, severity) on the given links.
        system_id: our system id.
        component_id: our component id (191).
        clock: monotonic time [s], for the flood limits.
    """

    def __init__(self, table: ParamTable, *, value: Callable[[Param], float],
                 set: Callable[[Param, float], str], links: Sequence[ParamLink],
                 send_text: Callable[[str, int, Sequence[ParamLink]], None],
                 system_id: int = 1, component_id: int = 191,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.table = table
        self._value = value
        self._set = set
        self.links = list(links)
        self._send_text = send_text
        self._ids = (system_id, component_id)
        self.sets_accepted = 0
        self.sets_refused = 0
        self.dropped = 0
        self._clock = clock
        self._sets = TokenBucket(SET_BURST, SET_RATE_HZ, clock)
        self._reads = TokenBucket(READ_RATE_HZ, READ_RATE_HZ, clock)
        self._listed: dict[int, float] = {}  # id(link) -> when it was last sent the list

    def handle(self, msg: Any, link: ParamLink) -> None:
        """Process one received message (ignored unless parameter protocol for us)."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return
        target = (msg.target_system, msg.target_component)
        if kind == "PARAM_SET":
            if target == self._ids and self._allowed(self._sets.take()):
                self._on_set(msg, link)
            return
        if target[0] != self._ids[0] or target[1] not in (self._ids[1], _BROADCAST):
            return
        if kind == "PARAM_REQUEST_LIST":
            now = self._clock()
            if self._allowed(now - self._listed.get(id(link), -math.inf) >= LIST_INTERVAL_S):
                self._listed[id(link)] = now
                for each in self.table.params:
                    self._send_value(each, [link])
            return
        if not self._allowed(self._reads.take()):
            return
        requested = self._requested(msg)
        if requested is not None:
            self._send_value(requested, [link])

    def _allowed(self, ok: bool) -> bool:
        if not ok:
            self.dropped += 1
        return ok

    def _requested(self, msg: Any) -> Param | None:
        index = int(msg.param_index)
        if index >= 0:
            return self.table.params[index] if index < len(self.table) else None
        return self.table.find(_param_id(msg.param_id))

    def _on_set(self, msg: Any, link: ParamLink) -> None:
        name = _param_id(msg.param_id)
        param = self.table.find(name)
        if param is None:
            self._send_text(f"neurotrack: no parameter {name!r} (PARAM_SET ignored)",
                            SEVERITY_WARNING, [link])
            return
        value = float(msg.param_value)
        try:
            when = self._set(param, value)
        except ParamRefusedError as exc:
            self.sets_refused += 1
            kept = self._value(param)
            self._send_text(f"neurotrack: refused {exc} (kept {kept:g})", SEVERITY_WARNING,
                            [link])
            self._send_value(param, self.links)
            return
        self.sets_accepted += 1
        self._send_value(param, self.links)
        self._send_text(f"neurotrack: {name} = {self._value(param):g} {param.unit}, "
                        f"applies {when}", SEVERITY_INFO, [link])

    def _send_value(self, param: Param, links: Sequence[ParamLink]) -> None:
        index, count = self.table.index(param.name), len(self.table)
        value = self._value(param)
        for link in links:
            link.send(link.mav.param_value_encode(param.name.encode("ascii"), value,
                                                  PARAM_TYPE, count, index))
