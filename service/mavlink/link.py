"""One asyncio MAVLink 2 link: a socket or serial port, a parser, signing, heartbeats.

A :class:`MavlinkLink` owns one endpoint spelled as pymavlink spells it
(``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``,
``/dev/ttyACM0,57600`` or ``serial:/dev/ttyACM0:57600``; the grammar is
:mod:`neurotrack.link.urls`, docs/LINKS.md). Bytes come in through
asyncio (datagram/stream protocols; ``loop.add_reader`` on the serial fd), are
parsed by pymavlink's MAVLink 2 parser and handed, on the event loop, to every
registered handler. Nothing here blocks the loop and nothing here reads a socket
from a thread.

Signing (MAVLink 2): with a 32-byte key every frame we send is signed, and a
received frame reaches the handlers only if its signature checks out and it is no
replay: :mod:`.replay` checks the signature before the timestamp (pymavlink's own
check records the timestamp first, so forged frames could lock a sender out) in
one replay window per key shared by every link of the process. The only ids that may arrive
unsigned are those in :data:`UNSIGNED_ALLOWED_IDS` (RADIO_STATUS: telemetry radios
inject it and cannot sign; it carries no command and we act on none of it).
Heartbeats, poses, commands and mission traffic must be signed. Everything refused
is counted (``rejected_unsigned``, ``rejected_bad_signature``).

Containment: a handler that raises on a message never stops the link or the
other handlers. The exception is counted (``handler_errors``), logged with its
traceback the first time for each (handler, message, exception) kind and then
once per :data:`FAULT_LOG_INTERVAL_S` with the count since, and the sender gets
the protocol's refusal when the message asked for an answer addressed to us:
COMMAND_ACK(MAV_RESULT_FAILED) for COMMAND_LONG/INT, MISSION_ACK(MAV_MISSION_ERROR)
for the mission protocol. Every handler gets this for free; handlers still
answer bad values themselves with the specific refusal.

The link sends its own HEARTBEAT (by default MAV_TYPE_ONBOARD_CONTROLLER,
MAV_AUTOPILOT_INVALID) right after opening and then at ``heartbeat_rate_hz``.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.link.ardupilot import COMPANION_COMPONENT
from neurotrack.link.urls import LinkUrl, parse_link_url

from ..transports.base import TransportError
from .replay import ReplayWindow, window_for
from .wire import ACCEPTED, NOTHING, TRUSTED, UdpWire, Wire, make_wire

__all__ = [
    "UNSIGNED_ALLOWED_IDS",
    "MavMessage",
    "MavlinkLink",
    "MavlinkLinkError",
    "MessageHandler",
]

log = logging.getLogger(__name__)

MavMessage = Any  # a pymavlink MAVLink_message (pymavlink ships no type hints)
MessageHandler = Callable[[MavMessage, "MavlinkLink"], None]

#: Message ids accepted without a valid signature when signing is on.
UNSIGNED_ALLOWED_IDS: frozenset[int] = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})

SIGNING_KEY_LEN = 32
#: A handler fault of one kind is logged at most once per this many seconds [s].
FAULT_LOG_INTERVAL_S = 60.0
_COMMANDS = frozenset({"COMMAND_LONG", "COMMAND_INT"})
_MISSION_REQUESTS = frozenset({
    "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL",
    "MISSION_REQUEST_LIST", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_SET_CURRENT",
})


class _MAVLink(mavlink2.MAVLink):  # type: ignore[misc]  # pymavlink ships no type hints
    """pymavlink's parser with the signature checked by a :class:`ReplayWindow`."""

    replay: ReplayWindow | None = None

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        window = self.replay
        if window is None or not window.verify(msgbuf, srcSystem, srcComponent):
            return False
        self.signing.timestamp = max(self.signing.timestamp, window.timestamp)
        return True
_link_ids = itertools.count(1)


class MavlinkLinkError(TransportError):
    """A MAVLink link cannot be opened or was misused."""


class _WireFile:
    """The ``file`` pymavlink's encoder writes packed frames to: our wire."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def write(self, buf: bytes | bytearray) -> None:
        self._link._write_frame(bytes(buf))


class MavlinkLink:
    """An asyncio MAVLink 2 endpoint with optional signing.

    Args:
        url: the endpoint: a MAVLink link URL, or one already parsed.
        name: a short name for logs and status ("autopilot", "gcs").
        source_system: our MAVLink system id.
        source_component: our MAVLink component id (191 = onboard computer).
        signing_key: a 32-byte MAVLink 2 signing key, or None for no signing.
        clock: the daemon clock [s] used for the ``last_heard`` stamps.
        heartbeat_rate_hz: our own HEARTBEAT rate [Hz]; 0 sends none.
        mav_type: the MAV_TYPE our heartbeat announces.
        speedup: clock seconds per real second (accelerated SITL), for the wire's
            reconnect delays.

    Raises:
        LinkUrlError: the URL is not a MAVLink URL of neurotrack.link.urls' grammar.
        ValueError: the key is not 32 bytes.
    """

    def __init__(
        self,
        url: str | LinkUrl,
        *,
        name: str,
        source_system: int = 1,
        source_component: int = COMPANION_COMPONENT,
        signing_key: bytes | None = None,
        clock: Callable[[], float] = time.monotonic,
        heartbeat_rate_hz: float = 1.0,
        mav_type: int = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        trusted: Callable[[MavMessage], bool] | None = None,
        speedup: float = 1.0,
    ) -> None:
        self.name = name
        if isinstance(url, LinkUrl):
            if url.kind != "mavlink":
                raise ValueError(f"link {name!r}: {url} is not a MAVLink URL")
            self.address = url
        else:
            self.address = parse_link_url(url, kinds=("mavlink",))
        self.url = str(self.address) if isinstance(url, LinkUrl) else url
        if signing_key is not None and len(signing_key) != SIGNING_KEY_LEN:
            raise ValueError(
                f"link {name!r}: signing key must be {SIGNING_KEY_LEN} bytes, "
                f"got {len(signing_key)}"
            )
        if not heartbeat_rate_hz >= 0.0:
            raise ValueError(
                f"link {name!r}: heartbeat_rate_hz must be >= 0, got {heartbeat_rate_hz}"
            )
        # Whose messages pin their sender's address in a udpin link's reply table:
        # with signing every accepted message is signed, so trusted; else the owner's
        # rule (the transport trusts the configured autopilot's sysid/compid).
        self._trusted = trusted
        self.counters: Counter[str] = Counter()
        self.mav: Any = _MAVLink(_WireFile(self), source_system, source_component)
        self.mav.robust_parsing = True
        self._signing_key = signing_key
        if signing_key is not None:
            self._setup_signing(signing_key)
        self._clock = clock
        self._heartbeat_period_s = 1.0 / heartbeat_rate_hz if heartbeat_rate_hz > 0 else None
        self._mav_type = mav_type
        self._speedup = speedup
        self._handlers: list[MessageHandler] = []
        self._last_heard: dict[tuple[int, int], float] = {}
        # (handler, message type, exception type) -> (last logged at [s], suppressed since)
        self._faults: dict[tuple[str, str, str], tuple[float, int]] = {}
        self._wire: Wire | None = None
        self._reply_to: Any = None  # where the datagram being dispatched came from
        self.source: Any = None  # the same, for handlers (a UDP (host, port), or None)
        self._tasks: set[asyncio.Task[None]] = set()
        self._state = "new"  # new -> open -> closed

    # ----------------------------------------------------------------- lifecycle

    async def open(self) -> None:
        """Bind/connect the endpoint and start the heartbeat. Idempotent while open.

        Raises:
            MavlinkLinkError: the endpoint cannot be opened (names URL and cause),
                or the link was already closed.
        """
        if self._state == "open":
            return
        if self._state == "closed":
            raise MavlinkLinkError(f"link {self.name!r} ({self.url}) was closed; make a new one")
        wire = make_wire(self.address, self._on_bytes, self.counters, self._speedup)
        try:
            await wire.start()
        except (OSError, ValueError) as exc:
            await wire.close()
            raise MavlinkLinkError(f"link {self.name!r}: cannot open {self.url}: {exc}") from exc
        self._wire = wire
        self._state = "open"
        if self._heartbeat_period_s is not None:
            self._spawn(self._heartbeat_loop(self._heartbeat_period_s))

    async def close(self) -> None:
        """Stop the heartbeat and release the endpoint. Idempotent."""
        if self._state == "closed":
            return
        self._state = "closed"
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for result in await asyncio.gather(*tasks, return_exceptions=True):
            if isinstance(result, Exception):  # a failed heartbeat must not fail close()
                log.error("link %s: background task failed: %r", self.name, result)
        self._tasks.clear()
        if self._wire is not None:
            await self._wire.close()
            self._wire = None

    @property
    def is_open(self) -> bool:
        """True between open() and close()."""
        return self._state == "open"

    @property
    def problem(self) -> str | None:
        """Why the endpoint is down right now ("connection refused"), None while it is up."""
        return None if self._wire is None else self._wire.problem

    @property
    def local_port(self) -> int | None:
        """The local port actually bound (useful with ``udpin:127.0.0.1:0``)."""
        return None if self._wire is None else self._wire.local_port

    async def __aenter__(self) -> MavlinkLink:
        await self.open()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    # ------------------------------------------------------------------ sending

    def add_handler(self, fn: MessageHandler) -> None:
        """Call ``fn(msg, link)`` on the event loop for every accepted message."""
        self._handlers.append(fn)

    def remove_handler(self, fn: MessageHandler) -> None:
        """Stop calling ``fn`` (no error if it was not registered)."""
        with contextlib.suppress(ValueError):
            self._handlers.remove(fn)

    def send(self, msg: MavMessage) -> None:
        """Pack ``msg`` with our ids, sequence and signature and send it (non-blocking).

        On a link that is not open the message is dropped and counted
        (``send_while_closed``), so shutdown races cannot raise in a control tick.
        """
        if self._state != "open":
            self.counters["send_while_closed"] += 1
            return
        replay = self.mav.replay
        if replay is not None:  # never behind what any link of this key has seen or sent
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, replay.timestamp)
        self.mav.send(msg)
        if replay is not None:
            replay.note_sent(self.mav.signing.timestamp)
        self.counters["messages_sent"] += 1

    def send_to(self, msg: MavMessage, source: Any) -> None:
        """Send ``msg`` to one sender only (``source`` as :attr:`source` gave it while its
        message was handled): a reply that other peers must not see, such as a refusal
        to a second ground station using the same ids. Elsewhere as :meth:`send`."""
        self._reply_to = source
        try:
            self.send(msg)
        finally:
            self._reply_to = None

    def send_heartbeat(self) -> None:
        """Send one HEARTBEAT announcing ``mav_type`` (autopilot INVALID, state ACTIVE)."""
        self.send(
            self.mav.heartbeat_encode(
                self._mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
            )
        )

    def feed(self, data: bytes) -> bool:
        """Parse ``data`` as if it had been received (tlog replay, benchmarks, tests).

        Returns:
            True if at least one message was accepted and dispatched.
        """
        return self._on_bytes(data, None) != NOTHING

    def last_heard_s(self, system: int, component: int) -> float | None:
        """Clock time [s] of the last accepted message from (system, component)."""
        return self._last_heard.get((system, component))

    @property
    def signing(self) -> bool:
        """True when a signing key is configured."""
        return self._signing_key is not None

    # ------------------------------------------------------------------ internals

    def _setup_signing(self, key: bytes) -> None:
        signing = self.mav.signing
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.allow_unsigned_callback = _allow_unsigned
        signing.link_id = next(_link_ids) % 256
        # 10 us units since 2015; moves forward across links and restarts (.replay).
        self.mav.replay = window_for(key)
        signing.timestamp = self.mav.replay.timestamp

    def _write_frame(self, frame: bytes) -> None:
        if self._wire is None:
            self.counters["send_while_closed"] += 1
            return
        if self._reply_to is not None and isinstance(self._wire, UdpWire):
            self._wire.write_to(frame, self._reply_to)
        else:
            self._wire.write(frame)

    def _on_bytes(self, data: bytes, source: Any = None) -> int:
        """Parse received bytes and dispatch every message they complete.

        Returns:
            ``wire.TRUSTED`` if a message from a trusted source was accepted, else
            ``wire.ACCEPTED`` if any was (valid, and signed if required), else
            ``wire.NOTHING``.
        """
        chunk = data
        accepted = NOTHING
        self.source = source
        while True:
            signing = self.mav.signing
            rejected_before = signing.reject_count
            badsig_before = signing.badsig_count
            msg = self.mav.parse_char(chunk)
            chunk = b""
            if msg is None:
                return accepted
            if signing.reject_count != rejected_before:
                bad = signing.badsig_count != badsig_before
                self.counters["rejected_bad_signature" if bad else "rejected_unsigned"] += 1
                continue
            accepted = max(self._accept(msg), accepted)

    def _accept(self, msg: MavMessage) -> int:
        msg_id = msg.get_msgId()
        if msg_id < 0:  # BAD_DATA (-1) or a message unknown to the dialect
            self.counters["bad_data" if msg.get_type() == "BAD_DATA" else "unknown_messages"] += 1
            return NOTHING
        if self._signing_key is not None and not msg.get_signed() and (
            msg_id not in UNSIGNED_ALLOWED_IDS
        ):
            self.counters["rejected_unsigned"] += 1  # pymavlink should have refused it already
            return NOTHING
        self.counters["messages_received"] += 1
        self._last_heard[(msg.get_srcSystem(), msg.get_srcComponent())] = self._clock()
        for handler in list(self._handlers):
            try:
                handler(msg, self)
            except Exception as exc:  # contained per message (module docstring)
                self._contain(handler, msg, exc)
        if self._signing_key is not None:
            return TRUSTED if msg.get_signed() else ACCEPTED
        return TRUSTED if self._trusted is not None and self._trusted(msg) else ACCEPTED

    def _contain(self, handler: MessageHandler, msg: MavMessage, exc: Exception) -> None:
        """Count, log (rate-limited per kind) and refuse a message a handler failed on."""
        self.counters["handler_errors"] += 1
        name = getattr(handler, "__qualname__", type(handler).__name__)
        kind = (name, msg.get_type(), type(exc).__name__)
        now = self._clock()
        logged = self._faults.get(kind)
        if logged is None or now - logged[0] >= FAULT_LOG_INTERVAL_S:
            since = f" ({logged[1]} more since the last report)" if logged else ""
            log.error("link %s: handler %s failed on %s: %s: %s%s", self.name, name,
                      msg.get_type(), type(exc).__name__, str(exc)[:80], since,
                      exc_info=exc if logged is None else None)
            self._faults[kind] = (now, 0)
        else:
            self._faults[kind] = (logged[0], logged[1] + 1)
        try:
            self._refuse(msg)
        except Exception:  # a refusal that cannot be packed must not escape either
            self.counters["refusal_errors"] += 1

    def _refuse(self, msg: MavMessage) -> None:
        """The protocol's 'failed' answer to a request addressed to us, if it has one."""
        ours = (self.mav.srcSystem, self.mav.srcComponent)
        target = (getattr(msg, "target_system", None), getattr(msg, "target_component", None))
        if target != ours:
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = msg.get_type()
        if kind in _COMMANDS:
            self.send(mavlink2.MAVLink_command_ack_message(
                int(msg.command), mavlink2.MAV_RESULT_FAILED, 0, 0, *src))
        elif kind in _MISSION_REQUESTS:
            mission_type = int(getattr(msg, "mission_type", 0))
            self.send(mavlink2.MAVLink_mission_ack_message(
                *src, mavlink2.MAV_MISSION_ERROR, mission_type))

    def _spawn(self, coro: Any) -> None:
        task: asyncio.Task[None] = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _heartbeat_loop(self, period_s: float) -> None:
        while True:
            self.send_heartbeat()
            self.counters["heartbeats_sent"] += 1
            await asyncio.sleep(period_s)


def _allow_unsigned(_mav: Any, msg_id: int) -> bool:
    """pymavlink's ``allow_unsigned_callback``: which ids may skip signing."""
    return msg_id in UNSIGNED_ALLOWED_IDS
