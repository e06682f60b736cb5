"""The MAVLink transport: an ArduPilot Rover (or the simulator) as seen from a companion.

In: LOCAL_POSITION_NED paired with the latest ATTITUDE -> :class:`PoseSample`
(ENU, through ``neurotrack.frames``, stamped on the daemon clock); HEARTBEAT ->
:class:`VehicleStatus`; GPS_GLOBAL_ORIGIN -> :class:`GlobalOrigin`; STATUSTEXT
(reassembled) -> :class:`LinkNotice`. Only messages from the configured autopilot
(sysid, compid) count; poses from anyone else are rejected and counted. A pose is
new only if its time_boot_ms advances: an equal stamp is a duplicate and an older
one out of order (counted ``duplicate_poses`` / ``out_of_order_poses``, dropped),
so a frozen stream ages into a stale-pose stop however often it arrives; a stamp
more than 1 s back is a reboot.

Out: SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED (8) with type_mask 1511
(use vx, vy, yaw_rate; vy = 0 always, since VY_IGNORE alone would make ArduPilot
ignore the velocity), vx = v, yaw_rate = -w (``neurotrack.frames``).

Stream rates: ArduPilot streams at 1 Hz unless asked. After the first heartbeat we
send SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED and ATTITUDE at ``stream_rate_hz``;
a DENIED answer (the rate is too fast for the autopilot's scheduler) steps that
stream down (40, 25, 20, 10 Hz) until one is accepted, and the granted rate is
logged once (``event=stream_rate_granted``). :class:`StreamRateMonitor` asks again
whenever the observed rate falls below ``min_rate_fraction`` of the granted one (a
GCS overwrote it), when the autopilot's boot time goes backwards (it rebooted),
when its heartbeat returns after a gap and when the wire reconnects (a TCP
autopilot restarted, a serial device back). :attr:`MavlinkTransport.pose_rate_hz`
is the rate at which positions actually arrive.

Engagement (``engage``, only with ``auto_engage``): DO_SET_MODE GUIDED, then ARM,
each retried every ``engage_retry_s`` until HEARTBEAT shows it (an ACK is never
trusted: a vehicle still booting may accept GUIDED and then come up in MANUAL).
It never fights the operator (:mod:`.engage_rules`): it engages a disarmed
vehicle or completes arming one already in GUIDED, never changes the mode of an
armed vehicle and never re-selects GUIDED once the vehicle left it; it raises
:class:`EngageRefusedError` instead. Without ``auto_engage`` no mode or arm
command is ever sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.frames import pose_from_ned, yaw_rate_enu_to_ned
from neurotrack.geometry import Command
from neurotrack.link.ardupilot import (
    ARMED_FLAG,
    AUTOPILOT_COMPONENT,
    AUTOPILOT_SYSTEM,
    COMPANION_COMPONENT,
    GUIDED_MODE,
    SETPOINT_FRAME,
    STEERING_PARAMS,
    VELOCITY_YAW_RATE_MASK,
    interval_us_for,
    mode_name,
    steering_from_servo_functions,
)
from neurotrack.link.urls import LinkUrl

from ..transports.base import (
    GlobalOrigin,
    LinkEvent,
    LinkNotice,
    PoseSample,
    Transport,
    TransportError,
    VehicleStatus,
    VehicleSteering,
)
from .engage import STARTUP_SETTLE_HEARTBEATS, EngagementWatch, EngageRefusedError, EngageStep
from .link import MavlinkLink, MavMessage
from .statustext import StatustextAssembler
from .streams import StreamGrant, StreamRateMonitor

log = logging.getLogger(__name__)

_ACK_WAIT_S = 2.0  # a SET_MESSAGE_INTERVAL unanswered this long is taken as lost [clock s]
POSE_STREAMS = (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_ATTITUDE)
_CLOSED = object()


class TransportClosedError(TransportError):
    """recv() on a transport that has been closed."""


@dataclass(frozen=True, slots=True)
class MavlinkTransportOptions:
    """How to talk to the autopilot.

    Attributes:
        url: the autopilot link: a MAVLink link URL, or one already parsed (config).
        autopilot_system: the autopilot's sysid; poses from anyone else are rejected.
        autopilot_component: the autopilot's compid.
        stream_rate_hz: the LOCAL_POSITION_NED / ATTITUDE rate to request first [Hz];
            a DENIED rate steps down (:data:`.streams.RATE_LADDER_HZ`).
        auto_engage: engage() may set GUIDED and arm; otherwise it sends nothing.
        signing_key: 32-byte MAVLink 2 signing key, or None.
        clock: the daemon clock [s] (stamps, rate measurement).
        speedup: clock seconds per real second (accelerated SITL): the wire's retry delays.
        source_system: our sysid.
        source_component: our compid (191 = onboard computer).
        open_timeout_s: open() gives up after this long without a heartbeat [real s];
            None waits for ever.
        min_rate_fraction: re-request a stream observed below this fraction of its rate.
        rerequest_interval_s: at least this long between requests of one stream [clock s].
        heartbeat_timeout_s: an autopilot heartbeat gap longer than this means the
            link was lost; streams are re-requested when it returns [clock s].
        attitude_max_age_s: a position is paired only with an ATTITUDE received at
            most this long ago [clock s] and stamped (time_boot_ms) at most this far
            from the position; otherwise it is dropped (``pose_without_attitude``).
        engage_retry_s: wait this long for HEARTBEAT to confirm a mode/arm command
            before sending it again [real s].
        queue_size: events kept for recv(); the oldest is dropped when full.
    """

    url: str | LinkUrl
    autopilot_system: int = AUTOPILOT_SYSTEM
    autopilot_component: int = AUTOPILOT_COMPONENT
    stream_rate_hz: float = 50.0
    auto_engage: bool = False
    signing_key: bytes | None = None
    clock: Callable[[], float] = time.monotonic
    speedup: float = 1.0
    source_system: int = 1
    source_component: int = COMPANION_COMPONENT
    open_timeout_s: float | None = None
    min_rate_fraction: float = 0.5
    rerequest_interval_s: float = 2.0
    heartbeat_timeout_s: float = 3.0
    attitude_max_age_s: float = 0.5
    engage_retry_s: float = 2.0
    queue_size: int = 256

    def __post_init__(self) -> None:
        checks = {
            "stream_rate_hz": 0.0 < self.stream_rate_hz <= 1e3,
            "min_rate_fraction": 0.0 < self.min_rate_fraction <= 1.0,
            "rerequest_interval_s": self.rerequest_interval_s > 0.0,
            "heartbeat_timeout_s": self.heartbeat_timeout_s > 0.0,
            "attitude_max_age_s": self.attitude_max_age_s > 0.0,
            "engage_retry_s": self.engage_retry_s > 0.0,
            "queue_size": self.queue_size >= 1,
            "autopilot_system": 1 <= self.autopilot_system <= 255,
            "autopilot_component": 1 <= self.autopilot_component <= 255,
        }
        bad = [name for name, ok in checks.items() if not ok]
        if self.open_timeout_s is not None and not self.open_timeout_s > 0.0:
            bad.append("open_timeout_s")
        if bad:
            values = ", ".join(f"{name}={getattr(self, name)!r}" for name in bad)
            raise ValueError(f"MavlinkTransportOptions: out of range: {values}")


class MavlinkTransport(Transport):
    """The daemon's link to an ArduPilot-like autopilot (module docstring)."""

    def __init__(self, options: MavlinkTransportOptions) -> None:
        super().__init__()
        self.options = options
        self._autopilot = (options.autopilot_system, options.autopilot_component)
        self._clock = options.clock
        self.link = MavlinkLink(
            options.url,
            name="autopilot",
            source_system=options.source_system,
            source_component=options.source_component,
            signing_key=options.signing_key,
            clock=options.clock,
            trusted=self._from_autopilot,  # its address is pinned in the reply table
            speedup=options.speedup,
        )
        self.link.add_handler(self._on_message)
        self._events: asyncio.Queue[object] = asyncio.Queue(maxsize=options.queue_size + 1)
        self._streams = StreamRateMonitor(
            POSE_STREAMS,
            rate_hz=options.stream_rate_hz,
            min_fraction=options.min_rate_fraction,
            rerequest_interval_s=options.rerequest_interval_s,
        )
        # HEARTBEAT faster than ArduPilot's default 1 Hz (it grants 10 Hz): an arming, a
        # pilot's mode switch or a reboot is seen within 0.1 s, not up to 1 s later.
        self._beats = StreamRateMonitor((mavlink2.MAVLINK_MSG_ID_HEARTBEAT,),
                                        rate_hz=HEARTBEAT_RATE_HZ,
                                        rerequest_interval_s=options.rerequest_interval_s)
        self._texts = StatustextAssembler()
        self._heartbeat_seen = asyncio.Event()
        self._status_changed = asyncio.Event()
        self._status: VehicleStatus | None = None
        # the latest heartbeats, so an engage attempt begun just after the vehicle's
        # start-up still sees it (engage.EngagementWatch.begin)
        self._recent_status: deque[VehicleStatus] = deque(maxlen=STARTUP_SETTLE_HEARTBEATS)
        self._last_heartbeat_s: float | None = None
        # the latest ATTITUDE: (yaw_ned [rad], our stamp [s], its time_boot_ms [ms])
        self._attitude: tuple[float, float, int] | None = None
        self._last_boot_ms: int | None = None
        self._last_pose_boot_ms: int | None = None  # the last LOCAL_POSITION_NED accepted
        self._origin: tuple[float, float, float] | None = None
        self._last_origin_request_s: float | None = None
        # The steering kind from the autopilot's servo functions (PARAM_REQUEST_READ):
        # the values read so far, the requests made, and whether it was reported.
        self._servo_functions: dict[str, float] = {}
        self._steering_requests = 0
        self._last_steering_request_s: float | None = None
        self._steering_done = False
        self._t0_s = self._clock()
        # SET_MESSAGE_INTERVAL requests awaiting their COMMAND_ACK: (msg_id, sent at)
        self._interval_requests: deque[tuple[int, float]] = deque()
        self._pump: asyncio.Task[None] | None = None
        self._engagement: EngagementWatch | None = None  # the engage() attempt in progress

    # ------------------------------------------------------------ Transport hooks

    async def _open(self, wait_for_peer: bool) -> None:
        await self.link.open()
        if not wait_for_peer:
            self._pump = asyncio.get_running_loop().create_task(self._pump_loop())
            return
        try:
            async with asyncio.timeout(self.options.open_timeout_s):
                await self._heartbeat_seen.wait()
        except TimeoutError:
            await self.link.close()
            raise TransportError(
                f"no HEARTBEAT from autopilot {self._autopilot} on {self.options.url} "
                f"within {self.options.open_timeout_s} s"
            ) from None
        self._pump = asyncio.get_running_loop().create_task(self._pump_loop())

    async def _close(self) -> None:
        if self._pump is not None:
            self._pump.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._pump
            self._pump = None
        await self.link.close()
        self._put(_CLOSED)

    async def _send(self, cmd: Command) -> None:
        if not self.link.is_open:
            raise TransportError("MAVLink transport is not open")
        self.link.send(self.setpoint_message(cmd))

    async def _recv(self) -> LinkEvent:
        item = await self._events.get()
        if item is _CLOSED:
            self._put(_CLOSED)  # wake any other waiter too
            raise TransportClosedError("MAVLink transport closed")
        assert isinstance(item, PoseSample | VehicleStatus | GlobalOrigin | LinkNotice
                          | VehicleSteering)
        return item

    # ------------------------------------------------------------------- public

    def setpoint_message(self, cmd: Command) -> MavMessage:
        """The SET_POSITION_TARGET_LOCAL_NED for a command (BODY_NED, mask 1511)."""
        boot_ms = int((self._clock() - self._t0_s) * 1000.0) & 0xFFFFFFFF
        return self.link.mav.set_position_target_local_ned_encode(
            boot_ms, *self._autopilot, SETPOINT_FRAME, VELOCITY_YAW_RATE_MASK,
            0.0, 0.0, 0.0,  # position (ignored)
            float(cmd.v), 0.0, 0.0,  # vx forward [m/s], vy = 0, vz (ignored)
            0.0, 0.0, 0.0,  # acceleration (ignored; ArduPilot drops the message otherwise)
            0.0, float(yaw_rate_enu_to_ned(cmd.w)),  # yaw (ignored), yaw_rate [rad/s] cw+
        )

    @property
    def link_problem(self) -> str | None:
        """The link's last error while it is down (e.g. "connection refused"), else None."""
        return self.link.problem

    @property
    def vehicle_status(self) -> VehicleStatus | None:
        """The latest status from the autopilot's HEARTBEAT."""
        return self._status

    async def engage(self) -> None:
        """Set GUIDED, then arm; each step retried until HEARTBEAT confirms it.

        Does nothing (and sends nothing) unless ``auto_engage`` is set. Runs until
        engaged; bound it with ``asyncio.timeout`` if needed. It never fights the
        operator: it engages a disarmed vehicle, or completes arming one already in
        GUIDED; it never changes the mode of an armed vehicle (someone is driving
        it) and never re-selects GUIDED after the vehicle left it during the attempt
        (the operator took it over). In both cases it sends nothing more and raises.

        Raises:
            EngageRefusedError: the vehicle is armed in another mode, or it left
                GUIDED during the attempt; the message says which.
        """
        if not self.options.auto_engage:
            log.info("auto_engage is off: waiting for the operator to select GUIDED and arm")
            return
        watch = EngagementWatch()
        watch.begin(tuple(self._recent_status))
        self._engagement = watch
        try:
            await self._engage(watch)
        except EngageRefusedError as exc:
            self.counters.bump("engage_refused")
            log.warning("auto_engage gave up: %s", exc)
            raise
        finally:
            self._engagement = None

    async def _engage(self, watch: EngagementWatch) -> None:
        while True:  # bounded by the caller (the daemon: ENGAGE_TIMEOUT_S)
            step = watch.next_step(self._status)
            if step is EngageStep.DONE:
                return
            if step is EngageStep.SET_GUIDED:
                self.counters.bump("engage_attempts")
                self._command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, float(GUIDED_MODE))
            elif step is EngageStep.ARM:
                self.counters.bump("engage_attempts")
                self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            await self._wait_status_change(self.options.engage_retry_s)

    # ----------------------------------------------------------------- internals

    def _put(self, item: object) -> None:
        if self._events.full():
            self._events.get_nowait()
            self.counters.bump("events_dropped")
        self._events.put_nowait(item)

    def _command(self, command: int, *params: float) -> None:
        padded = (list(params) + [0.0] * 7)[:7]
        self.link.send(self.link.mav.command_long_encode(*self._autopilot, command, 0, *padded))

    async def _wait_status_change(self, timeout_s: float) -> None:
        """Wait for the next two heartbeats (the first may predate our command)."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout_s):
                for _ in range(2):
                    self._status_changed.clear()
                    await self._status_changed.wait()
                    if self._status is not None and self._status.engaged:
                        return
                    if self._engagement is not None and self._engagement.refusal is not None:
                        return

    async def _pump_loop(self) -> None:
        """Periodic work: stream-rate checks, origin requests, text timeouts."""
        connects_seen = self.link.counters["connects"]
        while True:
            now = self._clock()
            connects = self.link.counters["connects"]
            if connects != connects_seen:  # the wire came back (TCP, serial): ask again
                connects_seen = connects
                self._force_streams(now)
            for msg_id in self._streams.poll(now):
                self._request_interval(msg_id)
            for msg_id in self._beats.poll(now):
                self._request_interval(msg_id, self._beats.rate_for(msg_id))
            self._maybe_request_origin(now)
            self._maybe_request_steering(now)
            for text in self._texts.poll(now):
                self._put(LinkNotice(text.text, text.severity, now))
            await asyncio.sleep(0.05)

    def _force_streams(self, now: float) -> None:
        """Ask again for every stream, the pose streams and the heartbeat, at the next
        poll (link regained, autopilot back or rebooted)."""
        self._streams.force(now)
        self._beats.force(now)

    def _request_interval(self, msg_id: int, rate_hz: float | None = None) -> None:
        """SET_MESSAGE_INTERVAL for a pose stream (at its negotiated rung), or for
        ``rate_hz`` (the heartbeat, not counted among the stream requests)."""
        if rate_hz is None:
            rate_hz = self._streams.rate_for(msg_id)
            self.counters.bump("stream_requests")
        interval_us = float(interval_us_for(rate_hz))
        now = self._clock()
        while self._interval_requests and now - self._interval_requests[0][1] > _ACK_WAIT_S:
            self._interval_requests.popleft()  # never answered: forget it
        self._interval_requests.append((msg_id, now))
        self._command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_us)

    def _on_interval_result(self, accepted: bool) -> None:
        """A SET_MESSAGE_INTERVAL answer: ArduPilot answers a link's commands in order,
        so it belongs to the oldest request still waiting."""
        if not self._interval_requests:
            return
        msg_id, _ = self._interval_requests.popleft()
        if msg_id == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            self._beats.on_result(msg_id, accepted)  # denied: 1 Hz heartbeats still work
            return
        grant = self._streams.on_result(msg_id, accepted)
        if grant is not None:
            self._report_grant(grant)

    def _report_grant(self, grant: StreamGrant) -> None:
        name = mavlink2.mavlink_map[grant.msg_id].msgname
        denied = ", ".join(f"{r:g}" for r in grant.denied_hz)
        if grant.granted_hz is None:
            log.warning("event=stream_rate_denied stream=%s asked_hz=%g denied_hz=%s: poses "
                        "stay at the autopilot's default rate", name, grant.asked_hz, denied)
            return
        log.info("event=stream_rate_granted stream=%s rate_hz=%g asked_hz=%g denied_hz=%s",
                 name, grant.granted_hz, grant.asked_hz, denied or "-")

    @property
    def pose_rate_hz(self) -> float:
        """LOCAL_POSITION_NED arrivals per second over the last window [Hz] (measured)."""
        return self._streams.observed_rate_hz(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                              self._clock())

    def granted_rate_hz(self, msg_id: int) -> float | None:
        """The rate the autopilot accepted for a stream [Hz] (None before, or never)."""
        return self._streams.granted_hz(msg_id)

    def _forget_origin(self) -> None:
        """Ask for GPS_GLOBAL_ORIGIN again (at the next poll, then every 5 s until it
        comes) and report it even if unchanged: a rebooted ArduPilot sets a new origin
        where the rover stands, and sends it only when asked."""
        self._origin = None
        self._last_origin_request_s = None

    def _maybe_request_origin(self, now: float) -> None:
        if self._origin is not None or self._last_heartbeat_s is None:
            return
        if self._last_origin_request_s is None or now - self._last_origin_request_s >= 5.0:
            self._last_origin_request_s = now
            origin_id = float(mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            self._command(mavlink2.MAV_CMD_REQUEST_MESSAGE, origin_id)

    def _maybe_request_steering(self, now: float) -> None:
        """Ask for the servo functions that say car or skid, every 2 s until both are
        answered, at most STEERING_REQUESTS times (then the daemon plans as for a car)."""
        if self._steering_done or self._last_heartbeat_s is None:
            return
        last = self._last_steering_request_s
        if last is not None and now - last < 2.0:
            return
        if self._steering_requests >= STEERING_REQUESTS:
            self._steering_done = True
            log.warning("event=steering_unknown asked=%s answered=%s: planning starts as "
                        "for a car (set limits.steering to skip the question)",
                        ",".join(STEERING_PARAMS), ",".join(self._servo_functions) or "none")
            return
        self._steering_requests += 1
        self._last_steering_request_s = now
        for name in STEERING_PARAMS:
            if name not in self._servo_functions:
                self.link.send(self.link.mav.param_request_read_encode(
                    *self._autopilot, name.encode("ascii"), -1))

    def _on_param_value(self, msg: MavMessage, now: float) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        if self._steering_done or name not in STEERING_PARAMS:
            return
        self._servo_functions[name] = float(msg.param_value)
        if len(self._servo_functions) < len(STEERING_PARAMS):
            return
        self._steering_done = True
        kind = steering_from_servo_functions(self._servo_functions)
        evidence = ",".join(f"{k}={v:g}" for k, v in sorted(self._servo_functions.items()))
        if kind is None:
            log.warning("event=steering_unknown %s: neither a steering servo nor left/right "
                        "throttles; planning starts as for a car", evidence)
            return
        self._put(VehicleSteering(kind, evidence, now))

    def _on_message(self, msg: MavMessage, _link: MavlinkLink) -> None:
        handler = self._HANDLERS.get(msg.get_type())
        if handler is None:
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source != self._autopilot and not (
            handler is MavlinkTransport._on_statustext and source[0] == self._autopilot[0]
        ):
            if handler is MavlinkTransport._on_position:
                self.counters.poses_rejected += 1
                self.counters.bump("wrong_source")
            return
        handler(self, msg, self._clock())

    def _on_heartbeat(self, msg: MavMessage, now: float) -> None:
        if self._last_heartbeat_s is not None and (
            now - self._last_heartbeat_s > self.options.heartbeat_timeout_s
        ):
            self.counters.bump("heartbeat_gaps")
            self._force_streams(now)  # the autopilot came back: it may have rebooted
            self._forget_origin()
        self._last_heartbeat_s = now
        self._beats.note(mavlink2.MAVLINK_MSG_ID_HEARTBEAT, now)
        mode = int(msg.custom_mode)
        self._status = VehicleStatus(
            guided=mode == GUIDED_MODE,
            armed=bool(msg.base_mode & ARMED_FLAG),
            mode_name=mode_name(mode),
            stamp_s=now,
            custom_mode=mode,
        )
        self._recent_status.append(self._status)
        if self._engagement is not None:
            self._engagement.observe(self._status)
        self._put(self._status)
        self._status_changed.set()
        if not self._heartbeat_seen.is_set():
            self._heartbeat_seen.set()
            self._force_streams(now)

    def _note_boot_ms(self, boot_ms: int, now: float) -> None:
        """Notice a reboot: the autopilot's boot clock going back by more than 1 s (but
        not its 32-bit millisecond counter wrapping, after 49.7 days of uptime)."""
        last = self._last_boot_ms
        if last is not None and boot_ms + 1000 < last and not _wrapped(last, boot_ms):
            self.counters.bump("autopilot_reboots")
            self._force_streams(now)  # a rebooted ArduPilot streams at 1 Hz again
            self._forget_origin()
        self._last_boot_ms = boot_ms

    def _new_pose_stamp(self, boot_ms: int) -> bool:
        """True if a LOCAL_POSITION_NED stamped ``boot_ms`` is a new pose.

        Freshness comes from the vehicle's clock, not from arrival: a frame whose
        time_boot_ms equals the last one is a duplicate (a frozen estimator, a frame
        forwarded twice) and one up to 1 s older is out of order; neither is a pose,
        so a pose that stops advancing ages into a stop however often it arrives. A
        stamp more than 1 s back is the autopilot rebooted (or its clock wrapped):
        a new epoch, accepted.
        """
        last = self._last_pose_boot_ms  # of the last pose accepted
        if last is not None and last - 1000 <= boot_ms <= last:
            self.counters.bump("duplicate_poses" if boot_ms == last else "out_of_order_poses")
            return False
        return True

    def _from_autopilot(self, msg: MavMessage) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self._autopilot

    def _on_attitude(self, msg: MavMessage, now: float) -> None:
        self._streams.note(mavlink2.MAVLINK_MSG_ID_ATTITUDE, now)
        boot_ms = int(msg.time_boot_ms)
        self._note_boot_ms(boot_ms, now)
        yaw = float(msg.yaw)
        if not math.isfinite(yaw):  # a pose we cannot make: rejected, and no stale yaw kept
            self._attitude = None
            self.counters.poses_rejected += 1
            self.counters.bump("non_finite_pose")
            return
        self._attitude = (yaw, now, boot_ms)

    def _fresh_yaw(self, boot_ms: int, now: float) -> float | None:
        """The latest ATTITUDE's yaw if it belongs with a position taken at ``boot_ms``."""
        if self._attitude is None:
            return None
        yaw, stamp_s, att_boot_ms = self._attitude
        max_age_s = self.options.attitude_max_age_s
        if now - stamp_s > max_age_s or abs(boot_ms - att_boot_ms) > max_age_s * 1000.0:
            return None  # too old on our clock, or from another moment (or boot) on theirs
        return yaw

    def _on_position(self, msg: MavMessage, now: float) -> None:
        boot_ms = int(msg.time_boot_ms)
        self._note_boot_ms(boot_ms, now)
        if not self._new_pose_stamp(boot_ms):
            return
        self._streams.note(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, now)
        yaw = self._fresh_yaw(boot_ms, now)
        if yaw is None:
            self.counters.bump("pose_without_attitude")
            return
        pose = pose_from_ned(float(msg.x), float(msg.y), yaw)
        if not pose.is_finite():
            self.counters.poses_rejected += 1
            self.counters.bump("non_finite_pose")
            return
        self._last_pose_boot_ms = boot_ms  # (only an accepted pose sets the stamp to beat)
        self.counters.poses_received += 1
        speed = math.hypot(float(msg.vx), float(msg.vy))
        self._put(PoseSample(pose, now, boot_ms / 1000.0,
                             speed if math.isfinite(speed) else None))

    def _on_origin(self, msg: MavMessage, now: float) -> None:
        lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
        if not all(math.isfinite(v) for v in (lat, lon, alt)) or abs(lat) > 90 or abs(lon) > 180:
            self.counters.bump("bad_origin")
            return
        if (lat, lon, alt) == self._origin:
            return  # ArduPilot repeats it; an event only when it is new or changed
        self._origin = (lat, lon, alt)
        self._put(GlobalOrigin(lat, lon, alt, now))

    def _on_statustext(self, msg: MavMessage, now: float) -> None:
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        text = self._texts.add(
            source, int(msg.severity), msg.text, int(getattr(msg, "id", 0)),
            int(getattr(msg, "chunk_seq", 0)), now,
        )
        if text is not None:
            if self._origin is None and "origin set" in text.text:
                self._last_origin_request_s = None  # ArduPilot's "EKF3 IMU0 origin set": ask now
            self._put(LinkNotice(text.text, text.severity, now))

    def _on_command_ack(self, msg: MavMessage, now: float) -> None:
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if target not in ((0, 0), (self.options.source_system, self.options.source_component)):
            return  # another client's answer (a GCS on the same link)
        accepted = msg.result == mavlink2.MAV_RESULT_ACCEPTED
        if msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._on_interval_result(accepted)  # a DENIED rate is negotiated, not an error
            if not accepted:
                self.counters.bump("stream_rates_denied")
            return
        if not accepted:
            self.counters.bump("commands_refused")
            log.info("autopilot refused command %d (result %d)", msg.command, msg.result)

    _HANDLERS: ClassVar[dict[str, Callable[[MavlinkTransport, Any, float], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "ATTITUDE": _on_attitude,
        "LOCAL_POSITION_NED": _on_position,
        "GPS_GLOBAL_ORIGIN": _on_origin,
        "STATUSTEXT": _on_statustext,
        "COMMAND_ACK": _on_command_ack,
        "PARAM_VALUE": _on_param_value,
    }


HEARTBEAT_RATE_HZ = 10.0  # asked of the autopilot (ArduPilot's default: 1 Hz)
STEERING_REQUESTS = 5  # PARAM_REQUEST_READ rounds for the steering kind before giving up
_BOOT_MS_WRAP = 1 << 32  # time_boot_ms is a uint32 of milliseconds (49.7 days)


def _wrapped(last_ms: int, now_ms: int) -> bool:
    """True if going from ``last_ms`` to ``now_ms`` is the counter wrapping (within 10 s)."""
    return last_ms > _BOOT_MS_WRAP - 10_000 and now_ms < 10_000
