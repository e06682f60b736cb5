"""An ArduPilot-Rover-like MAVLink 2 vehicle over the simulated plant.

It behaves as ArduPilot Rover 4.x does towards a companion computer (see
docs/PROTOCOL_NOTES.md, checked against Rover/GCS_MAVLink_Rover.cpp and
Rover/mode_guided.cpp), and deliberately no kinder:

* HEARTBEAT from (sysid 1, compid 1), MAV_TYPE_GROUND_ROVER, ARDUPILOTMEGA, the
  Rover custom mode and the armed bit of the plant.
* COMMAND_LONG / COMMAND_INT: DO_SET_MODE, COMPONENT_ARM_DISARM (refused for
  ``arm_delay_s`` after boot unless forced with 21196), SET_MESSAGE_INTERVAL
  (DENIED, with ArduPilot's STATUSTEXT, when shorter than its scheduler allows at
  ``sched_loop_rate_hz``: above 40 Hz at the default 50), REQUEST_MESSAGE,
  PREFLIGHT_REBOOT_SHUTDOWN (refused while armed unless forced, as ArduPilot does;
  otherwise a reboot); all answered with COMMAND_ACK; SET_MODE.
* Streams LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT, SYS_STATUS (and
  HEARTBEAT) at 1 Hz until asked otherwise; GPS_GLOBAL_ORIGIN only when asked
  (REQUEST_MESSAGE or an interval), as ArduPilot; rates reset on reboot.
* SET_POSITION_TARGET_LOCAL_NED: GUIDED only, EKF origin needed, frames 1/7/8/9,
  Rover's type_mask rules (any ACC bit must be set, else dropped with the
  STATUSTEXT; any of VX/VY ignore bits kills velocity), speed clamped to WP_SPEED,
  yaw_rate positive clockwise, and the GUID_TIMEOUT (3 s) stop with its STATUSTEXT.
* STATUSTEXT over 50 characters split into chunks (same id, chunk_seq 0, 1, ...).
* Optional MAVLink 2 signing: unsigned or badly signed frames are dropped.

Everything on the wire is NED; the plant is ENU; the conversion goes through
:mod:`neurotrack.frames` and :mod:`neurotrack.link.geodesy` (ArduPilot's own
lat/lon conversion, so GLOBAL_POSITION_INT is where the autopilot would put it) only. Time is the
injected simulator clock (simulated seconds). The link is driven from the event
loop without blocking: ``loop.add_reader`` on the mavutil fd, draining
``recv_msg`` until it returns None. The rules themselves (how a setpoint is
read, STATUSTEXT chunking, key files) are pure functions in :mod:`.ardupilot_rules`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
from dataclasses import dataclass
from typing import Any

from neurotrack.frames import (
    theta_enu_to_yaw_ned,
    xy_enu_to_ned,
    yaw_rate_enu_to_ned,
    yaw_rate_ned_to_enu,
)
from neurotrack.geometry import Command, wrap_angle
from neurotrack.link.ardupilot import (
    AUTOPILOT_COMPONENT,
    AUTOPILOT_SYSTEM,
    GUIDED,
    GUIDED_TIMEOUT_S,
    GUIDED_TIMEOUT_TEXT,
    INITIALISING,
    MODE_NAMES,
    MODE_NUMBERS,
    REBOOT_AUTOPILOT,
    REBOOT_WHILE_ARMED_MAGIC,
    SCHED_LOOP_RATE_HZ,
    SELECTABLE_MODES,
    interval_denied_text,
    message_interval_result,
    min_message_interval_ms,
)
from neurotrack.link.clock import Clock
from neurotrack.link.geodesy import check_latlon, enu_to_latlon_e7
from neurotrack.link.urls import parse_link_url

from .ardupilot_rules import (
    ARM_REFUSED_TEXT,
    FORCE_ARM_MAGIC,
    GuidedTarget,
    interpret_setpoint,
    statustext_chunks,
)
from .plant import CAR, SKID, Plant
from .text_echo import TextEcho

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

mavlink: Any = mavutil.mavlink
log = logging.getLogger("neurotrack.sim.vehicle")

MAX_BURST = 50  # stream instants sent per wake-up at most, per message
_HEADER_LEN = 10  # MAVLink 2: magic, len, flags x2, seq, sysid, compid, msgid x3

STREAMED = {  # message id -> name; 1 Hz by default (but ON_REQUEST), as a fresh ArduPilot link
    0: "HEARTBEAT", 1: "SYS_STATUS", 30: "ATTITUDE", 32: "LOCAL_POSITION_NED",
    33: "GLOBAL_POSITION_INT", 49: "GPS_GLOBAL_ORIGIN", 242: "HOME_POSITION",
}  # fmt: skip
# ArduPilot SITL set its mode again this long after its start-up ended (the RC mode
# switch's first reading): a GUIDED set in between was overwritten [s].
MODE_SWITCH_READ_S = 0.4
# Sent only when asked (REQUEST_MESSAGE, or a SET_MESSAGE_INTERVAL): ArduPilot Rover
# does not stream GPS_GLOBAL_ORIGIN by default (docs/ARDUPILOT.md, "streams").
# HOME_POSITION neither: ArduPilot sends it once when home is set (and when asked).
ON_REQUEST = frozenset({49, 242})
# PARAM_VALUE answers by steering kind: the servo functions tell a car from a skid
# (ardurover --model rover / rover-skid), FRAME_CLASS is 1 on both (type: MAV_PARAM_TYPE).
_PARAM_INT8, _PARAM_INT16, _PARAM_REAL32 = 2, 4, 9
STEERING_PARAMS = {
    CAR: {"FRAME_CLASS": (1.0, _PARAM_INT8), "SERVO1_FUNCTION": (26.0, _PARAM_INT16),
          "SERVO3_FUNCTION": (70.0, _PARAM_INT16)},
    SKID: {"FRAME_CLASS": (1.0, _PARAM_INT8), "SERVO1_FUNCTION": (73.0, _PARAM_INT16),
           "SERVO3_FUNCTION": (74.0, _PARAM_INT16)},
}
_MANUAL_INPUT_MODES = {"MANUAL", "ACRO", "STEERING", "HOLD"}
_POSE_MESSAGES = frozenset({30, 32, 33})  # ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """The vehicle's identity, link and ArduPilot-like parameters.

    Attributes:
        url: the MAVLink link URL (:mod:`neurotrack.link.urls`: ``udpout:``, ``udpin:``,
            ``tcp:``, ``tcpin:`` or a serial device, e.g. a pseudo-terminal).
        sysid, compid: our MAVLink identity.
        home_lat_deg, home_lon_deg, home_alt_m: home: the EKF origin of the local frame
            at the first boot. A reboot sets the origin where the rover stands, as a
            real ArduPilot does (its origin is its first GPS fix; ArduPilot's SITL
            instead restarts its physics at ``--home``, docs/ARDUPILOT.md).
        wp_speed_mps: WP_SPEED, the clamp on setpoint speed [m/s].
        arm_delay_s: arming refused this long after (re)boot [s] (EKF start-up).
        origin_delay_s: no EKF origin (no GPS_GLOBAL_ORIGIN, setpoints ignored)
            this long after (re)boot [s].
        mode_reset_s: if given, the vehicle starts up as ArduPilot does: it reports
            INITIALISING for this long after (re)boot, accepts (and reports) a mode
            set meanwhile, then applies the boot mode, overwriting it, and once more
            0.4 s later (seen on Rover SITL: INITIALISING, GUIDED accepted, MANUAL
            1.3 s after boot, a GUIDED then overwritten again 0.4 s later) [s].
        guided_timeout_s: GUID_TIMEOUT [s].
        default_rate_hz: stream rate of every streamed message until asked [Hz].
        sched_loop_rate_hz: SCHED_LOOP_RATE [Hz]: SET_MESSAGE_INTERVAL shorter than
            ArduPilot's rule allows at that loop rate is DENIED
            (``neurotrack.link.ardupilot.message_interval_result``; 40 Hz at 50).
        reboot_downtime_s: silent time after MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN [s].
        heading_p: heading controller gain for heading targets [1/s].
        signing_key: 32-byte MAVLink 2 signing key, or None.
    """

    url: str = "udpout:127.0.0.1:14550"
    sysid: int = AUTOPILOT_SYSTEM
    compid: int = AUTOPILOT_COMPONENT
    home_lat_deg: float = -35.363262
    home_lon_deg: float = 149.165237
    home_alt_m: float = 584.0
    wp_speed_mps: float = 2.0
    arm_delay_s: float = 0.0
    origin_delay_s: float = 0.0
    mode_reset_s: float | None = None
    guided_timeout_s: float = 3.0
    default_rate_hz: float = 1.0
    sched_loop_rate_hz: int = SCHED_LOOP_RATE_HZ
    reboot_downtime_s: float = 1.0
    heading_p: float = 2.0
    signing_key: bytes | None = None

    def __post_init__(self) -> None:
        parse_link_url(self.url, kinds=("mavlink",))
        check_latlon(self.home_lat_deg, self.home_lon_deg)
        min_message_interval_ms(self.sched_loop_rate_hz)  # raises on a bad loop rate
        for name in ("wp_speed_mps", "guided_timeout_s", "default_rate_hz", "reboot_downtime_s",
                     "heading_p"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        for name in ("arm_delay_s", "origin_delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.mode_reset_s is not None and not (
            math.isfinite(self.mode_reset_s) and self.mode_reset_s >= 0.0
        ):
            raise ValueError(f"mode_reset_s must be a finite number >= 0, got {self.mode_reset_s}")
        if not (1 <= self.sysid <= 255 and 0 <= self.compid <= 255):
            raise ValueError(f"bad MAVLink identity sysid={self.sysid} compid={self.compid}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(self.signing_key)}")


def mav_mission_ack(mav: Any, msg: Any, result: int) -> Any:
    """A MISSION_ACK of ``result`` to the sender of ``msg``, for its mission type."""
    return mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                  getattr(msg, "mission_type", 0))


class MavlinkVehicle:
    """The simulated autopilot on one MAVLink link.

    Args:
        plant: the rover it drives and reports.
        config: identity, link and parameters.
        clock: the simulator clock.

    Raises:
        ValueError: a connection string pymavlink cannot open.
    """

    def __init__(self, plant: Plant, config: VehicleConfig, clock: Clock) -> None:
        self.plant = plant
        self.config = config
        self.clock = clock
        try:
            self.conn: Any = mavutil.mavlink_connection(
                parse_link_url(config.url).pymavlink, source_system=config.sysid,
                source_component=config.compid,
                autoreconnect=True,
            )
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot open MAVLink link {config.url!r}: {exc}") from exc
        if config.signing_key is not None:
            self.conn.setup_signing(
                config.signing_key, sign_outgoing=True,
                allow_unsigned_callback=lambda _mav, msg_id: msg_id == 109,  # RADIO_STATUS
            )
        self.counters: dict[str, int] = {}
        self._reader_fd: int | None = None
        self._logged_state: tuple[str, bool] | None = None
        self._wake = asyncio.Event()
        self._echo = TextEcho(log)
        self._frozen: dict[int, Any] = {}  # pose messages held during a pose_freeze
        self._boot_seen = -1
        self._origin_enu = (0.0, 0.0)  # the EKF origin, ENU metres from home
        self._reset_link_state(clock.now())

    # -- lifecycle ----------------------------------------------------------------

    def _reset_link_state(self, now: float) -> None:
        default = 1.0 / self.config.default_rate_hz
        self._interval_s: dict[int, float | None] = {
            msg_id: None if msg_id in ON_REQUEST else default for msg_id in STREAMED}
        self._next_due_s: dict[int, float] = dict.fromkeys(STREAMED, now)
        self._target: GuidedTarget | None = None
        self._mode_epoch = self.plant.mode_changes
        self._text_id = 0
        self._boot_seen = self.plant.boot_count
        self._home_sent = False  # HOME_POSITION, once the origin is set after each boot
        self._startup_done = False
        self._startup_step = 0  # boot-mode overwrites done: end of start-up, mode switch
        if self.config.mode_reset_s is not None and not self.plant.armed:
            self.plant.set_mode(INITIALISING)  # as ArduPilot reports its start-up

    def close(self) -> None:
        """Stop reading and close the link. Idempotent."""
        if self._reader_fd is not None:
            asyncio.get_running_loop().remove_reader(self._reader_fd)
            self._reader_fd = None
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    async def run(self) -> None:
        """Serve the link until cancelled: read commands, stream telemetry, keep timeouts."""
        loop = asyncio.get_running_loop()
        try:
            self._watch_fd(loop)
            while True:
                now = self.clock.now()
                self.poll(now)
                self._watch_fd(loop)
                self._wake.clear()
                deadline = self._next_wake_s(now)
                # asyncio.timeout, not wait_for: 3.11's wait_for can swallow a
                # cancellation that races the event, leaving this task running.
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self._real_s(deadline - now)):
                        await self._wake.wait()
        finally:
            self.close()

    def _real_s(self, sim_s: float) -> float:
        return max(sim_s, 0.0) / self.clock.speedup

    def _watch_fd(self, loop: asyncio.AbstractEventLoop) -> None:
        fd = self.conn.fd if self.conn is not None else None
        if fd == self._reader_fd:
            return
        if self._reader_fd is not None:
            loop.remove_reader(self._reader_fd)
        self._reader_fd = fd
        if fd is not None:
            loop.add_reader(fd, self._on_readable)

    def _next_wake_s(self, now: float) -> float:
        wake = min(
            (self._next_due_s[m] for m, i in self._interval_s.items() if i is not None),
            default=now + 1.0,
        )
        target = self._target
        if target is not None:
            wake = min(wake, target.t_s + self.config.guided_timeout_s + 1e-3)
            if target.yaw_ned_rad is not None:
                wake = min(wake, now + 0.02)  # heading controller at 50 Hz
        if self.plant.is_down(now):  # silent: nothing is due until it is back
            wake = self.plant.down_until_s
        return max(min(wake, now + 0.5), now)

    # -- the periodic part --------------------------------------------------------

    def poll(self, now: float) -> None:
        """Everything time-driven: reboot handling, GUIDED timeout/heading, streams."""
        self.plant.advance_to(now)
        if self.plant.is_down(now):
            return
        if self.plant.boot_count != self._boot_seen:
            here = self.plant.state
            self._origin_enu = (here.x, here.y)  # ArduPilot: the origin is its first GPS fix
            log.info("t=%.3f rebooted (booted at t=%.3f): %s, disarmed, stream rates reset,"
                     " EKF origin where it stands (%.2f, %.2f m from home)",
                     now, self.plant.boot_t_s, self.plant.mode, here.x, here.y)
            self._reset_link_state(now)
        self._finish_startup(now)
        self._log_state(now)
        if self.plant.mode_changes != self._mode_epoch or self.plant.mode != GUIDED:
            self._target = None
            self._mode_epoch = self.plant.mode_changes
        self._update_guided(now)
        if not self._home_sent and self._origin_known(now):
            self._home_sent = True
            self._send_message(242, now)
        self._send_streams(now)

    def _log_state(self, now: float) -> None:
        state = (self.plant.mode, self.plant.armed)
        if state != self._logged_state:
            self._logged_state = state
            log.info("t=%.3f mode %s, %s", now, state[0], "armed" if state[1] else "disarmed")

    def _finish_startup(self, now: float) -> None:
        """With ``mode_reset_s``: the start-up ends in the boot mode, overwriting any mode
        set while the vehicle reported INITIALISING (as ArduPilot's INITIAL_MODE does),
        and sets it once more :data:`MODE_SWITCH_READ_S` later (ArduPilot's first
        reading of the RC mode switch, which SITL's RC input holds at MANUAL)."""
        reset_s = self.config.mode_reset_s
        if reset_s is None or self._startup_done:
            return
        since_boot_s = now - self.plant.boot_t_s
        for k, at_s in enumerate((reset_s, reset_s + MODE_SWITCH_READ_S)):
            if self._startup_step == k and since_boot_s >= at_s:
                self._startup_step += 1
                self.plant.set_mode(self.plant.boot_mode)
        self._startup_done = self._startup_step == 2

    def _update_guided(self, now: float) -> None:
        """The GUID_TIMEOUT notice (the plant itself stops on time) and heading control."""
        target = self._target
        if target is None:
            return
        if now > target.t_s + self.config.guided_timeout_s:
            self._target = None
            text = GUIDED_TIMEOUT_TEXT.replace(f"{GUIDED_TIMEOUT_S:.0f}secs",
                                               f"{self.config.guided_timeout_s:.0f}secs")
            self.send_text(text, mavlink.MAV_SEVERITY_WARNING)
            return
        if target.yaw_ned_rad is not None:
            self._command(self._heading_command(target), now)

    def _command(self, cmd: Command, now: float) -> None:
        """Drive the plant; without a fresh target it stops after GUID_TIMEOUT."""
        target = self._target
        assert target is not None
        hold_s = target.t_s + self.config.guided_timeout_s - now
        self.plant.command(cmd, now, max(hold_s, 1e-6))
        self._mode_epoch = self.plant.mode_changes

    def _heading_command(self, target: GuidedTarget) -> Command:
        assert target.yaw_ned_rad is not None
        yaw_now = theta_enu_to_yaw_ned(self.plant.state.theta)
        rate = self.config.heading_p * wrap_angle(target.yaw_ned_rad - yaw_now)
        return Command(target.speed_mps, yaw_rate_ned_to_enu(rate))

    def _send_streams(self, now: float) -> None:
        """Send every stream instant due by ``now``, in time order, each built at its instant.

        In accelerated time the task wakes at most about once per real
        millisecond, so several instants of a 50 Hz stream can fall due between
        two wake-ups; each is sent with its own time_boot_ms and the pose of its
        own instant (up to MAX_BURST per stream; further behind, it skips ahead).
        """
        due: list[tuple[float, int]] = []
        for msg_id, interval in self._interval_s.items():
            if interval is None:
                continue
            t = self._next_due_s[msg_id]
            for _ in range(MAX_BURST):
                if t > now + 1e-9:
                    break
                due.append((t, msg_id))
                t += interval
            self._next_due_s[msg_id] = t if t > now else now + interval
        due.sort()
        for t, msg_id in due:
            self._send_message(msg_id, t)

    def _send_message(self, msg_id: int, t_s: float) -> None:
        msg = self._build_or_frozen(msg_id, t_s)
        if msg is not None:
            self._send(msg, t_s)

    def _build_or_frozen(self, msg_id: int, now: float) -> Any:
        """The message for ``now``, or during a pose_freeze fault the pose message of the
        moment it froze, time_boot_ms and all (the rover moves on regardless)."""
        if not self.plant.faults.pose_freeze(now):
            self._frozen.clear()
            return self._build(msg_id, now)
        if msg_id not in _POSE_MESSAGES:  # other messages go on (and keep the freeze)
            return self._build(msg_id, now)
        if msg_id not in self._frozen:
            self._frozen[msg_id] = self._build(msg_id, now)
            self._count("pose_frozen")
        return self._frozen[msg_id]

    def _build(self, msg_id: int, now: float) -> Any:
        boot_ms = int((now - self.plant.boot_t_s) * 1000.0) & 0xFFFFFFFF
        mav = self.conn.mav
        if msg_id == 0:
            return self._heartbeat(mav)
        if msg_id == 1:
            return mav.sys_status_encode(0, 0, 0, 100, 12600, 100, 90, 0, 0, 0, 0, 0, 0)
        if msg_id in (49, 242):
            if not self._origin_known(now):
                return None
            cfg = self.config
            origin_lat_e7, origin_lon_e7 = enu_to_latlon_e7(*self._origin_enu, cfg.home_lat_deg,
                                                            cfg.home_lon_deg)
            alt_mm = round(cfg.home_alt_m * 1000.0)
            if msg_id == 242:  # home is the origin: where the rover stood at its first fix
                return mav.home_position_encode(origin_lat_e7, origin_lon_e7, alt_mm, 0.0, 0.0,
                                                0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                                int(now * 1e6))
            return mav.gps_global_origin_encode(origin_lat_e7, origin_lon_e7, alt_mm,
                                                int(now * 1e6))
        m = self.plant.measure(now)
        if m is None:
            self._count("pose_suppressed")
            return None
        yaw = theta_enu_to_yaw_ned(m.pose.theta)
        v_north, v_east = xy_enu_to_ned(m.v * math.cos(m.pose.theta), m.v * math.sin(m.pose.theta))
        if msg_id == 30:
            return mav.attitude_encode(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, yaw_rate_enu_to_ned(m.w))
        x_north, y_east = xy_enu_to_ned(m.pose.x - self._origin_enu[0],
                                        m.pose.y - self._origin_enu[1])
        if msg_id == 32:
            return mav.local_position_ned_encode(
                boot_ms, x_north, y_east, 0.0, v_north, v_east, 0.0
            )
        lat_e7, lon_e7 = enu_to_latlon_e7(m.pose.x, m.pose.y, self.config.home_lat_deg,
                                          self.config.home_lon_deg)
        hdg_cdeg = round(math.degrees(yaw) * 100.0) % 36000
        return mav.global_position_int_encode(
            boot_ms, lat_e7, lon_e7, round(self.config.home_alt_m * 1000.0),
            0, round(v_north * 100.0), round(v_east * 100.0), 0, hdg_cdeg,
        )

    def _heartbeat(self, mav: Any) -> Any:
        mode = self.plant.mode
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if mode in _MANUAL_INPUT_MODES:
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.plant.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        state = mavlink.MAV_STATE_ACTIVE if self.plant.armed else mavlink.MAV_STATE_STANDBY
        return mav.heartbeat_encode(
            mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
            MODE_NUMBERS[mode], state,
        )

    def _origin_known(self, now: float) -> bool:
        return now - self.plant.boot_t_s >= self.config.origin_delay_s

    # -- sending ------------------------------------------------------------------

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def _send(self, msg: Any, now: float) -> None:
        """Pack (sequence numbers advance even for lost frames), then lose/corrupt/write."""
        if self.conn is None:
            return
        mav = self.conn.mav
        buf = bytearray(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        if self.plant.drop_message(now):
            self._count("tx_lost")
            return
        if self.plant.corrupt_frame(now):
            # Flip a payload or checksum byte (after the 10-byte MAVLink 2 header), so
            # the frame keeps its id and fails its CRC, as line noise usually makes it.
            buf[_HEADER_LEN + self.plant.random_byte_index(len(buf) - _HEADER_LEN)] ^= 0xFF
            self._count("tx_corrupted")
        self.conn.write(bytes(buf))
        self._count("tx")

    def send_text(self, text: str, severity: int) -> None:
        """Send a STATUSTEXT, split into 50-character chunks as ArduPilot does (and echo it)."""
        self._echo(self.clock.now(), severity, text)
        chunks = statustext_chunks(text)
        text_id = 0
        if len(chunks) > 1:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id
        now = self.clock.now()
        for seq, chunk in enumerate(chunks):
            self._send(self.conn.mav.statustext_encode(severity, chunk, text_id, seq), now)

    def _ack(self, msg: Any, command: int, result: int) -> None:
        ack = self.conn.mav.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._send(ack, self.clock.now())

    # -- receiving ------------------------------------------------------------------

    def _on_readable(self) -> None:
        for _ in range(10_000):  # bounded drain
            if self.conn is None:
                return
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError) as exc:
                self._count(f"recv_error_{type(exc).__name__}")
                return
            if msg is None:
                break
            self.handle(msg)
        self._wake.set()

    def _for_us(self, msg: Any) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.config.sysid) and component in (0, self.config.compid)

    def handle(self, msg: Any) -> None:
        """Act on one received message as the autopilot would."""
        now = self.clock.now()
        self.plant.advance_to(now)  # so faults due by now (reboot, mode change) are in force
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._count("rx_bad")
            return
        if self.plant.is_down(now) or self.plant.drop_message(now):
            self._count("rx_lost")
            return
        if self.config.signing_key is not None and not getattr(msg, "_signed", False):
            self._count("rx_unsigned")
            return
        if not self._for_us(msg):
            self._count("rx_not_for_us")
            return
        self._count("rx")
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg, now)
        elif kind in {"COMMAND_LONG", "COMMAND_INT"}:
            self._on_command(msg, now)
        elif kind == "SET_MODE":
            result = self._set_mode(msg.base_mode, msg.custom_mode, now)
            self._ack(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)
        elif kind == "PARAM_REQUEST_READ":
            self._on_param_read(msg, now)
        elif kind == "MISSION_COUNT":
            # This vehicle flies no AUTO: it says so, rather than leave a GCS waiting
            # (ArduPilot accepts the upload; docs/ARDUPILOT.md, parity table).
            self._send(mav_mission_ack(self.conn.mav, msg, mavlink.MAV_MISSION_UNSUPPORTED), now)

    def _on_param_read(self, msg: Any, now: float) -> None:
        """PARAM_VALUE for a parameter this vehicle has (by name, or index >= 0); none
        for another, as ArduPilot sends nothing for a name it does not know."""
        table = STEERING_PARAMS.get(self.plant.config.steering.kind, {})
        names = list(table)
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else ""
        if name not in table:
            self._count("param_unknown")
            return
        value, kind = table[name]
        self._send(self.conn.mav.param_value_encode(name.encode("ascii"), value, kind,
                                                    len(names), names.index(name)), now)

    def _on_setpoint(self, msg: Any, now: float) -> None:
        if self.plant.mode != GUIDED or not self._origin_known(now):
            self._count("setpoint_ignored")
            return
        yaw_now = theta_enu_to_yaw_ned(self.plant.state.theta)
        result = interpret_setpoint(msg, yaw_now, self.config.wp_speed_mps, now)
        if isinstance(result, str):
            self._count("setpoint_rejected")
            self.send_text(result, mavlink.MAV_SEVERITY_INFO)
            return
        if result is None:
            self._count("setpoint_ignored")
            return
        self._count("setpoint_accepted")
        self._target = result
        if result.yaw_rate_ned_rad_s is not None:
            w = yaw_rate_ned_to_enu(result.yaw_rate_ned_rad_s)
            self._command(Command(result.speed_mps, w), now)
        else:
            self._command(self._heading_command(result), now)

    def _on_command(self, msg: Any, now: float) -> None:
        cmd = msg.command
        p1, p2 = float(msg.param1), float(msg.param2)
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(int(p1), int(p2), now)
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm(p1, p2, now)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p1), p2, now)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(int(p1), now)
        elif cmd == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            result = self._reboot_result(p1, float(msg.param6))
            self._ack(msg, cmd, result)
            if result == mavlink.MAV_RESULT_ACCEPTED:  # after the ACK, as ArduPilot does
                self.plant.reboot(now, self.config.reboot_downtime_s)
            return
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._ack(msg, cmd, result)

    def _reboot_result(self, p1: float, p6: float) -> int:
        """ArduPilot's answer to MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (reboot = param1 1):
        refused (FAILED) while armed unless param6 is its force value."""
        if round(p1) != REBOOT_AUTOPILOT:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if self.plant.armed and round(p6) != REBOOT_WHILE_ARMED_MAGIC:
            return int(mavlink.MAV_RESULT_FAILED)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _set_mode(self, base_mode: int, custom_mode: int, now: float) -> int:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        name = MODE_NAMES.get(custom_mode)
        if name not in SELECTABLE_MODES:  # unknown, INITIALISING or LEARNING (gone from Rover)
            self.send_text(f"Invalid mode {custom_mode}", mavlink.MAV_SEVERITY_WARNING)
            return int(mavlink.MAV_RESULT_FAILED)
        self.plant.set_mode(name)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _arm(self, p1: float, p2: float, now: float) -> int:
        if p1 == 0.0:
            self.plant.set_armed(False)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if p1 != 1.0:
            return int(mavlink.MAV_RESULT_DENIED)
        forced = round(p2) == FORCE_ARM_MAGIC
        if not forced and now - self.plant.boot_t_s < self.config.arm_delay_s:
            self.send_text(ARM_REFUSED_TEXT, mavlink.MAV_SEVERITY_CRITICAL)
            return int(mavlink.MAV_RESULT_FAILED)
        self.plant.set_armed(True)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _set_interval(self, msg_id: int, interval_us: float, now: float) -> int:
        if msg_id not in STREAMED:
            self.send_text(f"No ap_message for mavlink id ({msg_id})", mavlink.MAV_SEVERITY_INFO)
            return int(mavlink.MAV_RESULT_DENIED)
        if not math.isfinite(interval_us):
            return int(mavlink.MAV_RESULT_DENIED)
        result = message_interval_result(interval_us, self.config.sched_loop_rate_hz)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            if interval_us > 0.0:  # too fast for the loop (not a bad negative value)
                self.send_text(interval_denied_text(msg_id), mavlink.MAV_SEVERITY_WARNING)
            return int(result)
        interval = math.trunc(interval_us)
        if interval == -1:
            self._interval_s[msg_id] = None
            return int(mavlink.MAV_RESULT_ACCEPTED)
        interval_s = 1.0 / self.config.default_rate_hz if interval == 0 else interval_us * 1e-06
        self._interval_s[msg_id] = interval_s
        self._next_due_s[msg_id] = now
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _request_message(self, msg_id: int, now: float) -> int:
        if msg_id not in STREAMED:
            return int(mavlink.MAV_RESULT_DENIED)
        self._send_message(msg_id, now)
        return int(mavlink.MAV_RESULT_ACCEPTED)
