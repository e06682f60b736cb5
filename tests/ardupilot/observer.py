"""The judge's own MAVLink connection to ArduPilot SITL (a GCS: sysid 255, compid 190).

A reader thread records what ArduPilot reports, on ArduPilot's boot clock:
SIMSTATE (the simulator's true position and body rates), GLOBAL_POSITION_INT (the
EKF's position and velocity), HEARTBEAT (mode, armed), STATUSTEXT (reassembled),
COMMAND_ACK, PARAM_VALUE, GPS_GLOBAL_ORIGIN and HOME_POSITION. It asks for
SIMSTATE and GLOBAL_POSITION_INT at ``rate_hz`` on its own link (rates are per
link in ArduPilot, so this never changes what the daemon's link gets), and
HEARTBEAT at ``heartbeat_hz`` when that is set (the flights' judge asks 10 Hz, so an
arming is timed to 0.1 s, not to ArduPilot's default 1 Hz).

Time: ``t_s`` is the latest ``time_boot_ms`` heard (GLOBAL_POSITION_INT, ATTITUDE,
SYSTEM_TIME and others carry it; SIMSTATE has none and takes the latest). ``boot`` counts
reboots (the boot clock going back by more than 1 s). After
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN the SITL closes its ports and waits for a
connection on SERIAL0 again: the observer reconnects and asks for its streams again.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .judge import GeoPoint, RateSample, Sample, enu_from_geo, forward_speed_mps

MODE = {"MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "AUTO": 10,
        "RTL": 11, "SMART_RTL": 12, "GUIDED": 15, "INITIALISING": 16}
MODE_NAME = {v: k for k, v in MODE.items()}
ARMED_FLAG = 128
OBSERVER_RATE_HZ = 20.0  # SIMSTATE and GLOBAL_POSITION_INT on the observer's link [Hz]


@dataclass(frozen=True, slots=True)
class Heartbeat:
    wall_s: float
    t_s: float
    boot: int
    custom_mode: int
    armed: bool
    system_status: int = 0  # MAV_STATE: 1 BOOT, 2 CALIBRATING, 3 STANDBY, 4 ACTIVE

    @property
    def mode(self) -> str:
        return MODE_NAME.get(self.custom_mode, str(self.custom_mode))


@dataclass(frozen=True, slots=True)
class Text:
    wall_s: float
    t_s: float
    boot: int
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class Ack:
    wall_s: float
    command: int
    result: int


@dataclass(frozen=True, slots=True)
class TruthRow:
    """SIMSTATE on the boot clock: true position [degE7], yaw [rad], body z rate [rad/s]."""

    t_s: float
    boot: int
    lat_e7: int
    lon_e7: int
    yaw_rad: float
    zgyro_rad_s: float


@dataclass(frozen=True, slots=True)
class FusedRow:
    """GLOBAL_POSITION_INT: EKF position [degE7], velocity [m/s], heading [rad]."""

    t_s: float
    boot: int
    lat_e7: int
    lon_e7: int
    vn_mps: float
    ve_mps: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class Kept:
    """A whole message of a type the observer was asked to keep."""

    wall_s: float
    t_s: float
    boot: int
    kind: str
    msg: Any


class _SocketFile:
    """What pymavlink's MAVLink object writes to: the observer's current socket."""

    def __init__(self) -> None:
        self.sock: socket.socket | None = None
        self.lock = threading.Lock()

    def write(self, data: bytes) -> None:
        with self.lock:
            if self.sock is not None:
                with contextlib.suppress(OSError):
                    self.sock.sendall(data)


@dataclass
class Observer:
    """The judge's MAVLink connection to the SITL (a GCS, sysid 255 / compid 190).

    A reader thread records everything on ArduPilot's boot clock: ``t_s`` is the
    latest ``time_boot_ms`` seen (GLOBAL_POSITION_INT and SYSTEM_TIME carry it),
    ``boot`` counts reboots (the boot clock going back). After a reboot the SITL
    closes its ports and waits for SERIAL0 again: the observer reconnects and asks
    for its streams again (ArduPilot forgets them).
    """

    port: int
    speedup: float
    rate_hz: float = OBSERVER_RATE_HZ
    heartbeat_hz: float | None = None  # None: ArduPilot's default (1 Hz)
    source: tuple[int, int] = (255, 190)  # our (sysid, compid): a ground station
    heartbeats: list[Heartbeat] = field(default_factory=list)
    texts: list[Text] = field(default_factory=list)
    acks: list[Ack] = field(default_factory=list)
    truth: list[TruthRow] = field(default_factory=list)
    fused: list[FusedRow] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    messages: list[Kept] = field(default_factory=list)
    counts: Counter[str] = field(default_factory=Counter)
    keep: frozenset[str] = frozenset()  # message types kept whole in ``messages``
    origin: GeoPoint | None = None
    origins: list[tuple[int, GeoPoint]] = field(default_factory=list)  # (boot, origin) heard
    home: GeoPoint | None = None
    connects: int = 0

    def __post_init__(self) -> None:
        self._file = _SocketFile()
        self.mav = mavlink2.MAVLink(self._file, srcSystem=self.source[0],
                                    srcComponent=self.source[1])
        self.mav.robust_parsing = True
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t_ms = 0
        self._boot = 0
        self._chunks: dict[int, list[str]] = {}
        self._counted: dict[int, int] = {}
        self.mission_replies: list[tuple[str, int]] = []  # (kind, seq or ACK type)
        self.stream_ids: dict[int, float] = {
            mavlink2.MAVLINK_MSG_ID_SIMSTATE: self.rate_hz,
            mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.rate_hz,
        }
        if self.heartbeat_hz is not None:
            self.stream_ids[mavlink2.MAVLINK_MSG_ID_HEARTBEAT] = self.heartbeat_hz
        self._checked_s: float | None = None  # boot clock of the last stream check

    # -- life cycle

    def start(self, timeout_s: float = 20.0) -> None:
        self._connect(timeout_s)
        self._thread = threading.Thread(target=self._run, name="observer", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with self._file.lock:
            if self._file.sock is not None:
                self._file.sock.close()
                self._file.sock = None

    def _connect(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not self._stop.is_set():
            try:
                sock = socket.create_connection(("127.0.0.1", self.port), timeout=1.0)
            except OSError:
                if time.monotonic() > deadline:
                    return False
                time.sleep(0.05)
                continue
            sock.settimeout(0.2)
            with self._file.lock:
                self._file.sock = sock
            self.connects += 1
            return True
        return False

    def _check_streams(self) -> None:
        """On a heartbeat, once a second of the boot clock: ask again for any stream
        that ran below half its rate since the last check (a request sent while the
        SITL was still starting is lost; a reboot forgets them all)."""
        now, last = self.t_s, self._checked_s
        if last is not None and 0.0 <= now - last < 1.0:
            return
        span_s = 1.0 if last is None or now < last else now - last
        self._checked_s = now
        for msg_id, rate_hz in self.stream_ids.items():
            name = mavlink2.mavlink_map[msg_id].msgname
            heard = len(self.heartbeats) if name == "HEARTBEAT" else self.counts[name]
            if heard - self._counted.get(msg_id, 0) < 0.5 * rate_hz * span_s:
                self.set_message_interval(msg_id, rate_hz)
            self._counted[msg_id] = heard

    def _run(self) -> None:
        while not self._stop.is_set():
            sock = self._file.sock
            if sock is None:
                return
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                data = b""
            if not data:  # the SITL rebooted (or died): reconnect
                with self._file.lock:
                    sock.close()
                    self._file.sock = None
                if not self._connect(timeout_s=30.0):
                    return
                continue
            for msg in self.mav.parse_buffer(data) or ():
                self._record(msg)

    # -- recording

    @property
    def t_s(self) -> float:
        """ArduPilot's boot clock [s], as last heard."""
        return self._t_ms / 1000.0

    @property
    def boot(self) -> int:
        return self._boot

    def _clock(self, time_boot_ms: int) -> None:
        if time_boot_ms + 1000 < self._t_ms:
            self._boot += 1
        self._t_ms = time_boot_ms

    def _record(self, msg: Any) -> None:
        kind = msg.get_type()
        self.counts[kind] += 1
        if kind in self.keep:  # from anyone: the routing probe wants the GCS's too
            self.messages.append(Kept(time.monotonic(), self.t_s, self._boot, kind, msg))
        if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            return
        time_boot_ms = getattr(msg, "time_boot_ms", None)
        if time_boot_ms is not None and kind != "SIMSTATE":
            self._clock(time_boot_ms)
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg)

    def _on_global_position_int(self, msg: Any) -> None:
        yaw = math.radians(msg.hdg / 100.0) if msg.hdg != 65535 else math.nan
        self.fused.append(FusedRow(self.t_s, self._boot, msg.lat, msg.lon, msg.vx / 100.0,
                                   msg.vy / 100.0, yaw))

    def _on_simstate(self, msg: Any) -> None:
        self.truth.append(TruthRow(self.t_s, self._boot, msg.lat, msg.lng, msg.yaw, msg.zgyro))

    def _on_heartbeat(self, msg: Any) -> None:
        self._check_streams()
        self.heartbeats.append(Heartbeat(time.monotonic(), self.t_s, self._boot, msg.custom_mode,
                                         bool(msg.base_mode & ARMED_FLAG), msg.system_status))

    def _on_statustext(self, msg: Any) -> None:
        text = msg.text
        if msg.id:
            parts = self._chunks.setdefault(msg.id, [])
            parts.append(text)
            if len(text) == 50:
                return
            text = "".join(self._chunks.pop(msg.id))
        self.texts.append(Text(time.monotonic(), self.t_s, self._boot, msg.severity, text))

    def _on_command_ack(self, msg: Any) -> None:
        self.acks.append(Ack(time.monotonic(), msg.command, msg.result))

    def _on_param_value(self, msg: Any) -> None:
        self.params[msg.param_id] = msg.param_value

    def _on_gps_global_origin(self, msg: Any) -> None:
        origin = GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7)
        self.origins.append((self._boot, origin))
        if self.origin is None:  # the judge's frame stays the first one, across reboots
            self.origin = origin

    def _on_home_position(self, msg: Any) -> None:
        self.home = GeoPoint(msg.latitude * 1e-7, msg.longitude * 1e-7)

    def _on_mission_request_int(self, msg: Any) -> None:
        self.mission_replies.append(("int", msg.seq))

    def _on_mission_request(self, msg: Any) -> None:
        self.mission_replies.append(("legacy", msg.seq))

    def _on_mission_ack(self, msg: Any) -> None:
        self.mission_replies.append(("ack", msg.type))

    # -- acting (as the operator or the bench)

    def heartbeat(self, mav_type: int = mavlink2.MAV_TYPE_GCS) -> None:
        self.mav.heartbeat_send(mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                mavlink2.MAV_STATE_ACTIVE)

    def command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.mav.command_long_send(1, 1, command, 0, *p)

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        self.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, 0.0)

    def request_message(self, msg_id: int) -> None:
        self.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, msg_id)

    def set_mode(self, mode: str) -> None:
        self.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, MODE[mode])

    def arm(self, arm: bool = True) -> None:
        self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    # -- waiting and reading

    def wait(self, predicate: Callable[[], bool], what: str, *, sim_s: float,
             proc_alive: Callable[[], bool] | None = None, slack_s: float = 20.0) -> None:
        """Poll ``predicate`` for ``sim_s`` simulated seconds (as real time at the
        speedup, plus ``slack_s`` for a loaded machine); fails naming ``what``."""
        deadline = time.monotonic() + sim_s / self.speedup + slack_s
        while not predicate():
            if proc_alive is not None and not proc_alive():
                raise AssertionError(f"{what}: ArduPilot SITL exited")
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {sim_s:g} simulated s "
                                     f"(now t = {self.t_s:.1f} s)")
            time.sleep(0.02)

    def wait_sim_s(self, duration_s: float) -> None:
        """Wait until ArduPilot's clock has advanced by ``duration_s``."""
        self.wait(lambda: self._t_ms > 0, "ArduPilot's clock", sim_s=10.0)
        target = self.t_s + duration_s
        boot = self._boot
        self.wait(lambda: self.t_s >= target or self._boot != boot,
                  f"{duration_s:g} simulated s", sim_s=duration_s)

    def last_heartbeat(self) -> Heartbeat | None:
        return self.heartbeats[-1] if self.heartbeats else None

    def mode_is(self, mode: str, armed: bool | None = None) -> bool:
        hb = self.last_heartbeat()
        return (hb is not None and hb.custom_mode == MODE[mode]
                and (armed is None or hb.armed == armed))

    def track(self, boot: int | None = None) -> list[Sample]:
        """True positions (SIMSTATE) as ENU metres around the EKF origin."""
        origin = self.origin
        if origin is None:
            raise AssertionError("no GPS_GLOBAL_ORIGIN heard")
        rows = [r for r in list(self.truth) if boot is None or r.boot == boot]
        return [Sample(r.t_s, *enu_from_geo(origin, GeoPoint(r.lat_e7 * 1e-7, r.lon_e7 * 1e-7)))
                for r in rows]

    def fused_track(self, boot: int | None = None) -> list[Sample]:
        """EKF positions (GLOBAL_POSITION_INT) as ENU metres around the EKF origin."""
        origin = self.origin
        if origin is None:
            raise AssertionError("no GPS_GLOBAL_ORIGIN heard")
        rows = [r for r in list(self.fused) if boot is None or r.boot == boot]
        return [Sample(r.t_s, *enu_from_geo(origin, GeoPoint(r.lat_e7 * 1e-7, r.lon_e7 * 1e-7)))
                for r in rows]

    def yaw_rates(self, boot: int | None = None) -> list[RateSample]:
        """True yaw rate [rad/s], positive clockwise (SIMSTATE zgyro, flat ground)."""
        return [RateSample(r.t_s, r.zgyro_rad_s) for r in list(self.truth)
                if boot is None or r.boot == boot]

    def speeds(self, boot: int | None = None) -> list[RateSample]:
        """Forward speed [m/s] from the EKF velocity on its heading."""
        return [RateSample(r.t_s, forward_speed_mps(r.vn_mps, r.ve_mps, r.yaw_rad))
                for r in list(self.fused) if (boot is None or r.boot == boot)
                and math.isfinite(r.yaw_rad)]

    def engaged_at(self, mode: str, after_s: float = 0.0) -> float | None:
        """Boot time of the first heartbeat armed in ``mode`` at or after ``after_s``."""
        for hb in list(self.heartbeats):
            if hb.t_s >= after_s and hb.armed and hb.custom_mode == MODE[mode]:
                return hb.t_s
        return None

    def kept(self, kind: str, after_s: float = -1.0) -> list[Kept]:
        return [k for k in list(self.messages) if k.kind == kind and k.t_s >= after_s]

    def texts_matching(self, pattern: str) -> list[Text]:
        rx = re.compile(pattern)
        return [t for t in list(self.texts) if rx.search(t.text)]
