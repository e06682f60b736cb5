"""Scripted interactions run against ArduPilot SITL and against our simulator, side by side.

Each probe drives one peer over TCP with the observer's connection (a GCS, or a
companion where it matters) and returns what it saw as rows of (behaviour, value).
``python -m tests.ardupilot.parity`` runs every probe against a fresh ArduPilot
SITL (``--model rover``, and ``rover-skid`` where the model matters) and a fresh
``neurotrack sim`` (``--mavlink tcpin:...``), both at the same speed-up, and prints
one table; docs/ARDUPILOT.md records what it printed. Times are simulated seconds
on the peer's own boot clock.

    python -m tests.ardupilot.parity [--only PROBE,...] [--speedup 5] [--markdown]
"""

from __future__ import annotations

import argparse
import contextlib
import math
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from . import actions as op
from .judge import GeoPoint, enu_from_geo
from .observer import MODE_NAME, Observer
from .procs import ROOT, ArduPilotDist, ArduRover, find_ardupilot, free_port, kill_group, spawn

BODY_NED = 8
BODY_FRD = 12
MASK_VX_YAWRATE = 1511
ACC_BITS = 0b111 << 6
Rows = list[tuple[str, str]]


@dataclass
class Peer:
    """One autopilot under probe: ArduPilot SITL or our simulator."""

    kind: str  # "ArduPilot" | "sim"
    model: str
    obs: Observer
    speedup: float
    rover: ArduRover | None = None

    def wait_ready(self) -> None:
        op.wait_ready(self.obs, ardupilot=self.rover is not None)

    def extra_link(self, source: tuple[int, int]) -> Observer | None:
        """A second connection (ArduPilot SERIAL1); None where there is none."""
        if self.rover is None:
            return None
        link = Observer(self.rover.serial_port(1), speedup=self.speedup, source=source,
                        keep=frozenset({"MISSION_COUNT", "COMMAND_LONG", "STATUSTEXT"}))
        link.stream_ids = {}
        link.start()
        return link


KEEP = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "GPS_GLOBAL_ORIGIN",
                  "HOME_POSITION", "COMMAND_ACK", "MISSION_ACK", "STATUSTEXT"})


@contextlib.contextmanager
def ardupilot_peer(dist: ArduPilotDist, workdir: Path, model: str,
                   speedup: float) -> Iterator[Peer]:
    rover = ArduRover(dist, workdir, model=model, speedup=speedup)
    obs = None
    try:
        rover.start()
        obs = Observer(rover.serial_port(0), speedup=speedup, keep=KEEP)
        obs.stream_ids[mavlink2.MAVLINK_MSG_ID_ATTITUDE] = obs.rate_hz
        obs.start()
        yield Peer("ArduPilot", model, obs, speedup, rover)
    finally:
        if obs is not None:
            obs.close()
        rover.close()


@contextlib.contextmanager
def sim_peer(workdir: Path, speedup: float, *extra: str) -> Iterator[Peer]:
    workdir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    proc = spawn([sys.executable, "-m", "neurotrack", "sim", "--mavlink",
                  f"tcpin:127.0.0.1:{port}", "--speedup", f"{speedup:g}", *extra],
                 cwd=ROOT, log=workdir / "sim.log")
    obs = None
    try:
        obs = Observer(port, speedup=speedup, keep=KEEP)
        obs.stream_ids = {mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: obs.rate_hz,
                          mavlink2.MAVLINK_MSG_ID_ATTITUDE: obs.rate_hz}
        obs.start()
        yield Peer("sim", "unicycle", obs, speedup)
    finally:
        if obs is not None:
            obs.close()
        kill_group(proc)


# ------------------------------------------------------------------ helpers

def _acks(obs: Observer, command: int, after_wall_s: float) -> list[int]:
    return [a.result for a in list(obs.acks) if a.command == command and a.wall_s >= after_wall_s]


def _rate_hz(obs: Observer, kind: str, sim_s: float) -> float:
    before, t0 = obs.counts[kind], obs.t_s
    obs.wait_sim_s(sim_s)
    return (obs.counts[kind] - before) / max(obs.t_s - t0, 1e-9)


def _yaw(obs: Observer) -> float:
    att = obs.kept("ATTITUDE")
    return float(att[-1].msg.yaw) if att else math.nan


def _position(obs: Observer) -> tuple[float, float]:
    assert obs.origin is not None
    pos = obs.kept("GLOBAL_POSITION_INT")[-1].msg
    return enu_from_geo(obs.origin, GeoPoint(pos.lat * 1e-7, pos.lon * 1e-7))


def setpoint(obs: Observer, vx: float, yaw_rate: float, *, mask: int = MASK_VX_YAWRATE,
             frame: int = BODY_NED) -> None:
    obs.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, 0, 0, 0, vx, 0, 0,
                                               0, 0, 0, 0, yaw_rate)


def stream_setpoints(obs: Observer, sim_s: float, vx: float, yaw_rate: float,
                     **kw: int) -> None:
    """Setpoints at 10 Hz of simulated time for ``sim_s``."""
    end = obs.t_s + sim_s
    while obs.t_s < end:
        setpoint(obs, vx, yaw_rate, **kw)
        time.sleep(0.1 / obs.speedup)


def _ready_and_guided(peer: Peer) -> None:
    peer.wait_ready()
    op.set_mode_and_wait(peer.obs, "GUIDED")
    op.arm_and_wait(peer.obs)


def _texts_after(obs: Observer, t_s: float) -> list[str]:
    return [t.text for t in list(obs.texts) if t.t_s >= t_s]


# ------------------------------------------------------------------ probes

def probe_boot(peer: Peer) -> Rows:
    """Modes during start-up, an early GUIDED, arming refusals, origin and home."""
    obs = peer.obs
    obs.wait(lambda: obs.last_heartbeat() is not None, "first heartbeat", sim_s=10)
    first = obs.last_heartbeat()
    assert first is not None
    wall0 = time.monotonic()
    obs.set_mode("GUIDED")
    obs.wait_sim_s(1.0)
    early_ack = _acks(obs, mavlink2.MAV_CMD_DO_SET_MODE, wall0)
    arm_results: list[int] = []
    accepted_at = math.nan
    for _ in range(60):
        wall = time.monotonic()
        obs.arm()
        obs.wait_sim_s(1.0)
        got = _acks(obs, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, wall)
        arm_results += got
        if obs.last_heartbeat() is not None and obs.last_heartbeat().armed:  # type: ignore[union-attr]
            accepted_at = obs.t_s
            break
    modes = []  # heartbeats carry no time: seconds since the first one, on the wall x speedup
    for hb in list(obs.heartbeats):
        if not modes or modes[-1][0] != hb.mode:
            modes.append((hb.mode, (hb.wall_s - first.wall_s) * peer.speedup))
    refusals = sorted({t.text for t in obs.texts if t.text.startswith(("Arm", "PreArm"))})
    origin_texts = obs.texts_matching("origin set")
    origins = obs.kept("GPS_GLOBAL_ORIGIN")
    homes = obs.kept("HOME_POSITION")
    lpn = obs.kept("LOCAL_POSITION_NED")
    obs.arm(False)
    return [
        ("mode at the first heartbeat", first.mode),
        ("mode sequence during start-up (mode @ s after the first heartbeat)",
         ", ".join(f"{m} @ {t:.1f}" for m, t in modes)),
        ("DO_SET_MODE GUIDED sent at the first heartbeat: ACK", str(early_ack)),
        ("arming retried every 1 s: first accepted at t", f"{accepted_at:.1f}"),
        ("arming refusals: ACK results", str(sorted(set(arm_results) - {0}))),
        ("arming refusal texts", "; ".join(refusals) or "-"),
        ("'origin set' STATUSTEXT at t", f"{origin_texts[0].t_s:.1f}" if origin_texts else "-"),
        ("first GPS_GLOBAL_ORIGIN (unrequested) at t",
         f"{origins[0].t_s:.1f}" if origins else "never"),
        ("first HOME_POSITION at t", f"{homes[0].t_s:.1f}" if homes else "never"),
        ("first LOCAL_POSITION_NED at t", f"{lpn[0].t_s:.1f}" if lpn else "never"),
    ]


def probe_default_streams(peer: Peer) -> Rows:
    """What arrives on a link nobody has asked for anything, over 10 s after start-up."""
    obs = peer.obs
    peer.wait_ready()
    obs.wait_sim_s(5.0)
    before, t0 = dict(obs.counts), obs.t_s
    obs.wait_sim_s(10.0)
    span = obs.t_s - t0
    asked = {mavlink2.mavlink_map[i].msgname for i in obs.stream_ids}
    rates = {k: (v - before.get(k, 0)) / span for k, v in obs.counts.items()
             if k not in asked and k != "BAD_DATA"}
    shown = ", ".join(f"{k} {v:.1f}" for k, v in sorted(rates.items()) if v > 0)
    return [("messages streamed by default [Hz] (besides the observer's own)", shown),
            ("GPS_GLOBAL_ORIGIN repeated", f"{rates.get('GPS_GLOBAL_ORIGIN', 0.0):.2f} Hz"),
            ("HOME_POSITION repeated", f"{rates.get('HOME_POSITION', 0.0):.2f} Hz")]


def probe_stream_rates(peer: Peer) -> Rows:
    """SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED at falling rates: ACK and rate got."""
    obs = peer.obs
    peer.wait_ready()
    rows: Rows = []
    for hz in (50.0, 45.0, 40.0, 30.0, 25.0, 20.0, 10.0):
        wall, t0 = time.monotonic(), obs.t_s
        obs.set_message_interval(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, hz)
        obs.wait_sim_s(1.0)
        acks = _acks(obs, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, wall)
        got = _rate_hz(obs, "LOCAL_POSITION_NED", 5.0)
        texts = [t for t in _texts_after(obs, t0) if "rate" in t.lower()]
        rows.append((f"interval for {hz:g} Hz: ACK, rate received, text",
                     f"{acks} {got:.1f} Hz {texts[0]!r}" if texts else f"{acks} {got:.1f} Hz"))
    wall = time.monotonic()
    obs.set_message_interval(mavlink2.MAVLINK_MSG_ID_ODOMETRY, 10.0)
    obs.wait_sim_s(1.0)
    rows.append(("interval for ODOMETRY (331, not sent by Rover): ACK",
                 str(_acks(obs, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, wall))))
    obs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                0.0, 0.0)
    obs.wait_sim_s(1.0)
    rows.append(("interval 0 (default) afterwards: rate",
                 f"{_rate_hz(obs, 'LOCAL_POSITION_NED', 5.0):.1f} Hz"))
    return rows


def probe_heartbeat_rate(peer: Peer) -> Rows:
    """HEARTBEAT at its default rate, then asked for 10 Hz with SET_MESSAGE_INTERVAL: how
    soon a companion can see an arming (the daemon engages on the armed heartbeat)."""
    obs = peer.obs
    peer.wait_ready()
    rows: Rows = [("HEARTBEAT by default: rate", f"{_rate_hz(obs, 'HEARTBEAT', 5.0):.1f} Hz")]
    wall = time.monotonic()
    obs.set_message_interval(mavlink2.MAVLINK_MSG_ID_HEARTBEAT, 10.0)
    obs.wait_sim_s(1.0)
    acks = _acks(obs, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, wall)
    rows.append(("HEARTBEAT asked for 10 Hz: ACK, rate received",
                 f"{acks} {_rate_hz(obs, 'HEARTBEAT', 5.0):.1f} Hz"))
    return rows


def probe_guided(peer: Peer) -> Rows:
    """Setpoints: ignored outside GUIDED, turn sign, the timeout, the mask rules, frames."""
    obs = peer.obs
    peer.wait_ready()
    for msg_id in (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        obs.stream_ids[msg_id] = 20.0
        obs.set_message_interval(msg_id, 20.0)
    op.arm_and_wait(obs)  # armed in MANUAL: setpoints must do nothing
    x0, y0 = _position(obs)
    stream_setpoints(obs, 2.0, 0.5, 0.0)
    x1, y1 = _position(obs)
    rows: Rows = [("setpoints in MANUAL, armed: moved [m]", f"{math.hypot(x1 - x0, y1 - y0):.2f}")]
    op.set_mode_and_wait(obs, "GUIDED")
    yaw0 = _yaw(obs)
    stream_setpoints(obs, 4.0, 0.5, 0.3)
    dyaw = math.remainder(_yaw(obs) - yaw0, math.tau)
    speed = statistics.fmean(math.hypot(k.msg.vx, k.msg.vy) / 100.0
                             for k in obs.kept("GLOBAL_POSITION_INT", obs.t_s - 1.0))
    rows.append(("vx 0.5, yaw_rate +0.3 (1511, BODY_NED) for 4 s: NED yaw change, speed",
                 f"{dyaw:+.2f} rad, {speed:.2f} m/s"))
    last_sp = obs.t_s
    obs.wait(lambda: bool(obs.texts_matching("target not received")), "GUIDED timeout text",
             sim_s=10.0)
    text = obs.texts_matching("target not received")[-1]
    rows.append(("no setpoint after the last: STATUSTEXT, its delay",
                 f"{text.text!r} after {text.t_s - last_sp:.1f} s"))
    obs.wait_sim_s(2.0)
    t0 = obs.t_s
    stream_setpoints(obs, 1.0, 0.5, 0.0, mask=MASK_VX_YAWRATE & ~ACC_BITS)
    obs.wait_sim_s(0.5)
    rows.append(("mask without ACC_IGNORE: texts", "; ".join(sorted(set(
        t for t in _texts_after(obs, t0) if "Ignoring" in t or "ACC" in t))) or "none"))
    x1, y1 = _position(obs)
    stream_setpoints(obs, 2.0, 0.5, 0.0, frame=BODY_FRD)
    x2, y2 = _position(obs)
    rows.append(("frame 12 BODY_FRD, vx 0.5 for 2 s: moved [m]",
                 f"{math.hypot(x2 - x1, y2 - y1):.2f}"))
    rows.append(("LOCAL_POSITION_NED vs GLOBAL_POSITION_INT via get_distance_NE: max diff [m]",
                 _local_vs_global(obs)))
    obs.arm(False)
    return rows


def _local_vs_global(obs: Observer, window_ms: int = 2) -> str:
    assert obs.origin is not None
    glob = {k.msg.time_boot_ms: k.msg for k in obs.kept("GLOBAL_POSITION_INT")}
    diffs = []
    for k in obs.kept("LOCAL_POSITION_NED"):  # pairs sent within window_ms of each other
        t0 = k.msg.time_boot_ms
        g = next((glob[t] for t in range(t0 - window_ms, t0 + window_ms + 1) if t in glob), None)
        if g is None:
            continue
        east, north = enu_from_geo(obs.origin, GeoPoint(g.lat * 1e-7, g.lon * 1e-7))
        diffs.append(math.hypot(north - k.msg.x, east - k.msg.y))
    if not diffs:
        return f"no pairs within {window_ms} ms"
    return f"{max(diffs):.3f} over {len(diffs)} pairs within {window_ms} ms"


def probe_turn_in_place(peer: Peer) -> Rows:
    """vx 0, yaw_rate 0.5 rad/s for 4 s in GUIDED: does it pivot?"""
    obs = peer.obs
    _ready_and_guided(peer)
    x0, y0 = _position(obs)
    yaw0 = _yaw(obs)
    stream_setpoints(obs, 4.0, 0.0, 0.5)
    dyaw = math.remainder(_yaw(obs) - yaw0, math.tau)
    x1, y1 = _position(obs)
    obs.arm(False)
    return [(f"turn in place ({peer.model}): yaw change, displacement",
             f"{dyaw:+.2f} rad, {math.hypot(x1 - x0, y1 - y0):.2f} m")]


def probe_params(peer: Peer) -> Rows:
    """The parameters that tell a car from a skid, and the ones the daemon depends on."""
    obs = peer.obs
    peer.wait_ready()
    rows: Rows = []
    for name in ("FRAME_CLASS", "FRAME_TYPE", "SERVO1_FUNCTION", "SERVO3_FUNCTION",
                 "PILOT_STEER_TYPE", "WP_SPEED", "CRUISE_SPEED", "WP_RADIUS", "SCHED_LOOP_RATE",
                 "ATC_ACCEL_MAX", "INITIAL_MODE"):
        try:
            value = f"{op.get_param(obs, name, timeout_s=3.0):g}"
        except TimeoutError:
            value = "no PARAM_VALUE"
        rows.append((f"{name} ({peer.model})", value))
    return rows


def probe_mission(peer: Peer) -> Rows:
    """A three-item mission uploaded to the autopilot itself (1, 1)."""
    obs = peer.obs
    peer.wait_ready()
    assert obs.origin is not None
    items = [(0, obs.origin.lat_deg, obs.origin.lon_deg)] + [
        (3, obs.origin.lat_deg + 1e-4 * i, obs.origin.lon_deg) for i in (1, 2)]
    try:
        result = f"MISSION_ACK {op.upload_mission(obs, items, timeout_s=10.0)}"
    except TimeoutError:
        result = "no reply"
    return [("mission upload to the autopilot (1/1)", result)]


def probe_routing(peer: Peer) -> Rows:
    """Does a GCS's traffic for the companion (1/191) reach it over another port?"""
    companion = peer.extra_link((1, 191))
    if companion is None:
        return [("GCS -> companion (1/191) routing across links", "n/a: one link only")]
    obs = peer.obs
    try:
        peer.wait_ready()
        for _ in range(3):
            companion.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER)
            obs.wait_sim_s(1.0)
        obs.mav.mission_count_send(1, 191, 3, 0)
        obs.mav.command_long_send(1, 191, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        companion.mav.statustext_send(mavlink2.MAV_SEVERITY_INFO, b"from the companion")
        obs.wait_sim_s(2.0)
        got = sorted({k.kind for k in companion.messages if k.msg.get_srcSystem() == 255})
        back = [t for t in obs.kept("STATUSTEXT") if t.msg.get_srcComponent() == 191]
        return [("GCS -> companion (1/191) routing across links", f"forwarded: {got}"),
                ("companion STATUSTEXT -> GCS", "forwarded" if back else "not forwarded")]
    finally:
        companion.close()


def probe_reboot(peer: Peer) -> Rows:
    """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN when armed and when disarmed."""
    obs = peer.obs
    _ready_and_guided(peer)
    wall = time.monotonic()
    obs.command(mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
    obs.wait_sim_s(2.0)
    armed_ack = _acks(obs, mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, wall)
    armed_texts = [t for t in _texts_after(obs, obs.t_s - 2.0) if "eboot" in t]
    op.arm_and_wait(obs)
    obs.arm(False)
    obs.wait(lambda: obs.mode_is("GUIDED", armed=False), "disarmed", sim_s=10)
    obs.set_message_interval(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0)
    obs.wait_sim_s(2.0)
    before_hz = _rate_hz(obs, "LOCAL_POSITION_NED", 3.0)
    wall, boot, connects = time.monotonic(), obs.boot, obs.connects
    obs.command(mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
    try:
        obs.wait(lambda: obs.boot != boot, "boot clock restarting", sim_s=60.0)
        rebooted = True
    except AssertionError:
        rebooted = False
    ack = _acks(obs, mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, wall)
    rows: Rows = [
        ("reboot command while armed: ACK, texts", f"{armed_ack} {armed_texts}"),
        ("reboot command while disarmed: ACK", str(ack)),
        ("  boot clock restarted", "yes" if rebooted else "no"),
        ("  TCP connection dropped and re-accepted", "yes" if obs.connects > connects else "no"),
    ]
    if rebooted:
        obs.wait_sim_s(5.0)
        modes = [MODE_NAME.get(hb.custom_mode, "?") for hb in obs.heartbeats if hb.boot == obs.boot]
        rows += [("  modes after the reboot", " -> ".join(dict.fromkeys(modes))),
                 ("  LOCAL_POSITION_NED rate (10 Hz asked before)",
                  f"{before_hz:.1f} Hz before, {_rate_hz(obs, 'LOCAL_POSITION_NED', 5.0):.1f} Hz "
                  "after")]
    return rows


def probe_geodesy(peer: Peer) -> Rows:
    """LOCAL_POSITION_NED against GLOBAL_POSITION_INT through ArduPilot's get_distance_NE,
    far from the origin (our simulator starts 1.4 km away: ``--start=1000,1000,0``;
    ArduPilot always starts at its origin, so it is compared where it stands)."""
    obs = peer.obs
    peer.wait_ready()
    for msg_id in (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        obs.stream_ids[msg_id] = 10.0
        obs.set_message_interval(msg_id, 10.0)
    obs.wait_sim_s(3.0)
    lpn = obs.kept("LOCAL_POSITION_NED")[-1].msg
    return [("local NED vs global by get_distance_NE, standing still: max diff [m]",
             f"{_local_vs_global(obs, window_ms=200)} at {lpn.x:.0f} m N, {lpn.y:.0f} m E")]


PROBES: dict[str, Callable[[Peer], Rows]] = {
    "boot": probe_boot, "streams": probe_default_streams, "rates": probe_stream_rates,
    "guided": probe_guided, "turn": probe_turn_in_place, "params": probe_params,
    "mission": probe_mission, "routing": probe_routing, "reboot": probe_reboot,
    "geodesy": probe_geodesy, "heartbeat": probe_heartbeat_rate,
}
SIM_ARGS = {"geodesy": ("--start=1000,1000,0",)}
MODEL_DEPENDENT = {"turn", "params"}


def run(names: list[str], speedup: float, dist: ArduPilotDist,
        tmp: Path) -> list[tuple[str, str, str]]:
    """(behaviour, ArduPilot, sim) rows of the named probes."""
    out: list[tuple[str, str, str]] = []
    for name in names:
        probe = PROBES[name]
        models = ("rover", "rover-skid") if name in MODEL_DEPENDENT else ("rover",)
        ours: Rows = []
        with sim_peer(tmp / f"sim-{name}", speedup, *SIM_ARGS.get(name, ())) as peer:
            ours = _safely(probe, peer)
        for i, model in enumerate(models):
            with ardupilot_peer(dist, tmp / f"ap-{name}-{model}", model, speedup) as peer:
                theirs = _safely(probe, peer)
            for j, (what, value) in enumerate(theirs):
                sim_value = ours[j][1] if i == 0 and j < len(ours) else "(as above)"
                out.append((what, value, sim_value))
    return out


def _safely(probe: Callable[[Peer], Rows], peer: Peer) -> Rows:
    try:
        return probe(peer)
    except (AssertionError, TimeoutError) as exc:
        return [(f"{probe.__name__} stopped", str(exc).splitlines()[0])]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="ArduPilot SITL vs neurotrack sim, probe by probe")
    parser.add_argument("--only", help=f"comma-separated: {','.join(PROBES)}")
    parser.add_argument("--speedup", type=float, default=5.0)
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args(argv)
    dist = find_ardupilot()
    if isinstance(dist, str):
        print(dist, file=sys.stderr)
        return 2
    names = args.only.split(",") if args.only else list(PROBES)
    with tempfile.TemporaryDirectory(prefix="parity-") as tmp:
        rows = run(names, args.speedup, dist, Path(tmp))
    if args.markdown:
        print("| behaviour | ArduPilot SITL | neurotrack sim |\n|---|---|---|")
        for row in rows:
            print("| " + " | ".join(c.replace("|", "/") for c in row) + " |")
    else:
        for what, theirs, ours in rows:
            print(f"{what}\n    ArduPilot: {theirs}\n    sim:       {ours}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
