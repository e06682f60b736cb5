"""``neurotrack sim``: run the SITL rover until Ctrl-C, SIGTERM or ``--duration``.

Defaults match the daemon's (docs/ARCHITECTURE.md): the simulator is the
autopilot at (1, 1) and sends to ``udpout:127.0.0.1:14550``, where the daemon
listens. Bad flags exit 2 with a message naming the flag; a link or bus that
cannot be opened exits 1; a clean stop exits 0 with the log complete.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import signal
import sys
from pathlib import Path

from neurotrack.geometry import Pose
from neurotrack.link.ardupilot import SCHED_LOOP_RATE_HZ, SELECTABLE_MODES
from neurotrack.link.canframe import DEFAULT_DBC_PATH
from neurotrack.link.geodesy import check_latlon
from neurotrack.link.signing import read_signing_key
from neurotrack.link.urls import LinkUrlError, parse_link_url
from neurotrack.rover import RoverLimits, RoverParams

from .faults import FaultFileError, FaultSchedule
from .mavlink_vehicle import VehicleConfig
from .plant import STEERING_KINDS, UNKNOWN, PlantConfig, SensorModel, Steering
from .runner import CanOptions, SimOptions, Simulator

DEFAULT_MAVLINK = "udpout:127.0.0.1:14550"
_LOOPBACK_CAN = {"virtual", "udp_multicast"}


def _floats(text: str, count: int, what: str) -> list[float]:
    parts = text.split(",")
    if len(parts) != count:
        raise argparse.ArgumentTypeError(f"expected {what} ({count} comma-separated numbers)")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{what} must be finite, got {text!r}")
    return values


def _start(text: str) -> Pose:
    x, y, theta = _floats(text, 3, "x,y,theta [m, m, rad]")
    return Pose(x, y, theta)


def _home(text: str) -> tuple[float, float]:
    lat, lon = _floats(text, 2, "LAT,LON [deg]")
    try:
        check_latlon(lat, lon)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return lat, lon


def _noise(text: str) -> tuple[float, float]:
    pos, heading = _floats(text, 2, "POS_SIGMA_M,HEADING_SIGMA_RAD")
    if pos < 0 or heading < 0:
        raise argparse.ArgumentTypeError("noise sigmas must be >= 0")
    return pos, heading


def _positive(text: str) -> float:
    value = _floats(text, 1, "a number")[0]
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = _floats(text, 1, "a number")[0]
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _loop_rate(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of Hz, got {text}") from None
    if not 1 <= value <= 1000:
        raise argparse.ArgumentTypeError(f"must be within 1..1000 Hz, got {text}")
    return value


def _lag(text: str) -> float | None:
    return None if text.lower() == "none" else _positive(text)


def _mode(text: str) -> str:
    name = text.upper()
    if name not in SELECTABLE_MODES:
        valid = ", ".join(SELECTABLE_MODES)
        raise argparse.ArgumentTypeError(f"unknown mode {text!r}; valid: {valid}")
    return name


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``neurotrack sim``."""
    p = argparse.ArgumentParser(
        prog="neurotrack sim",
        description="Run the SITL rover until Ctrl-C, SIGTERM or --duration. A value that "
        "starts with '-' needs '=': --start=-1,2,0 --home=-35.36,149.16",
    )
    link = p.add_argument_group("links")
    link.add_argument("--mavlink", default=DEFAULT_MAVLINK, metavar="URL",
                      help=f"MAVLink link URL (docs/LINKS.md), or 'none' (default "
                      f"{DEFAULT_MAVLINK})")
    link.add_argument("--can-interface", metavar="I", help="python-can interface (e.g. socketcan)")
    link.add_argument("--can-channel", metavar="C", help="python-can channel (e.g. vcan0)")
    link.add_argument("--dbc", type=Path, default=DEFAULT_DBC_PATH, metavar="F",
                      help="CAN frame layout (default deploy/rover.dbc)")
    link.add_argument("--can-pose-hz", type=_positive, default=50.0, metavar="HZ",
                      help="CAN pose frame rate [Hz] (default 50)")
    link.add_argument("--signing-key", type=Path, metavar="FILE",
                      help="MAVLink 2 signing key: 64 hex characters or 32 raw bytes")
    link.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    world = p.add_argument_group("rover and world")
    world.add_argument("--start", type=_start, default=Pose(0.0, 0.0, 0.0), metavar="X,Y,THETA",
                       help="initial ENU pose [m, m, rad] (default 0,0,0)")
    world.add_argument("--home", type=_home, default=(-35.363262, 149.165237), metavar="LAT,LON",
                       help="home / EKF origin [deg] (default ArduPilot SITL's CMAC)")
    world.add_argument("--physics-hz", type=_positive, default=200.0, metavar="HZ",
                       help="plant integration rate [Hz]; one --log row per step (default 200)")
    world.add_argument("--lag-k", type=_lag, default=10.0, metavar="K",
                       help="actuator lag bandwidth [1/s], or 'none' for ideal (default 10)")
    world.add_argument("--max-speed", type=_positive, default=2.0, metavar="M/S",
                       help="the rover's top speed [m/s] (default 2)")
    world.add_argument("--max-accel", type=_positive, default=2.0, metavar="M/S2",
                       help="the rover's largest acceleration [m/s^2] (default 2)")
    world.add_argument("--max-yaw-rate", type=_positive, default=2.0, metavar="RAD/S",
                       help="the rover's largest turn rate [rad/s] (default 2)")
    world.add_argument("--max-yaw-accel", type=_positive, default=6.0, metavar="RAD/S2",
                       help="the rover's largest turn-rate change [rad/s^2] (default 6)")
    world.add_argument("--steering", choices=STEERING_KINDS, default=UNKNOWN,
                       help="car: yaw rate at most speed / --min-turn-radius, and a zero "
                            "speed target under 0.1 m/s coasts, as ArduPilot's SITL car; "
                            "skid: turns in place; both answer the servo functions that tell "
                            "them apart (SERVO1/3_FUNCTION). unknown (default): a skid that "
                            "answers no parameters")
    world.add_argument("--min-turn-radius", type=_positive, default=0.9, metavar="M",
                       help="a car's tightest turn [m] (default 0.9, ArduPilot's SITL car)")
    world.add_argument("--slip", type=_positive, default=1.0, metavar="F",
                       help="body speed / wheel speed in (0, 1] (default 1)")
    sensor = p.add_argument_group("sensor")
    sensor.add_argument("--noise", type=_noise, default=(0.0, 0.0), metavar="POS_M,HEAD_RAD",
                        help="pose noise sigmas (default 0,0)")
    sensor.add_argument("--heading-bias", type=float, default=0.0, metavar="RAD",
                        help="constant error added to the reported heading [rad] (default 0)")
    sensor.add_argument("--latency", type=_non_negative, default=0.0, metavar="S",
                        help="delay of every pose message [s] (default 0)")
    sensor.add_argument("--loss", type=_non_negative, default=0.0, metavar="P",
                        help="per-message loss probability in [0, 1]")
    sensor.add_argument("--seed", type=int, default=0,
                        help="random seed for --noise and --loss, so a run repeats (default 0)")
    ap = p.add_argument_group("autopilot")
    ap.add_argument("--boot-mode", type=_mode, default="MANUAL", metavar="MODE",
                    help="the mode the vehicle boots in, as ArduPilot Rover names it "
                    "(default MANUAL)")
    ap.add_argument("--arm-delay", type=_non_negative, default=0.0, metavar="S",
                    help="refuse to arm this long after boot (EKF start-up; default 0)")
    ap.add_argument("--origin-delay", type=_non_negative, default=0.0, metavar="S",
                    help="no EKF origin this long after boot (default 0)")
    ap.add_argument("--mode-reset", type=_non_negative, default=None, metavar="S",
                    help="start up as ArduPilot does: report INITIALISING for S seconds "
                    "after boot, accepting a mode change, then apply the boot mode, "
                    "overwriting it (default off)")
    ap.add_argument("--wp-speed", type=_positive, default=2.0, metavar="M/S",
                    help="WP_SPEED: setpoint speed clamp (default 2)")
    ap.add_argument("--sched-loop-rate", type=_loop_rate, default=SCHED_LOOP_RATE_HZ,
                    metavar="HZ", help="SCHED_LOOP_RATE: streams faster than ArduPilot's "
                    "scheduler allows are DENIED (default 50: at most 40 Hz)")
    run = p.add_argument_group("run")
    run.add_argument("--faults", type=Path, metavar="FILE", help="YAML fault script")
    run.add_argument("--speedup", type=_positive, default=1.0, metavar="N",
                     help="simulated seconds per real second (loopback links only)")
    run.add_argument("--duration", type=_positive, metavar="S", help="stop after S sim seconds")
    run.add_argument("--log", type=Path, metavar="PATH", help="ground-truth CSV")
    run.add_argument("-v", "--verbose", action="store_true",
                     help="print every STATUSTEXT, repeats included (by default a text "
                     "repeated within 5 s is counted, not reprinted)")
    return p


def options_from_args(args: argparse.Namespace) -> SimOptions:
    """Turn parsed flags into :class:`SimOptions`.

    Raises:
        ValueError: a combination or value the parts refuse, naming the flag.
    """
    mavlink_url = None
    if args.mavlink.lower() != "none":
        try:
            mavlink_url = parse_link_url(args.mavlink, kinds=("mavlink",))
        except LinkUrlError as exc:
            raise ValueError(f"--mavlink {args.mavlink!r}: {exc.problem}") from None
    if (args.can_interface is None) != (args.can_channel is None):
        raise ValueError("--can-interface and --can-channel go together")
    if args.speedup != 1.0:
        if mavlink_url is not None and not mavlink_url.is_loopback:
            raise ValueError(f"--speedup needs a loopback MAVLink link, not {args.mavlink!r}")
        if args.can_interface is not None and args.can_interface not in _LOOPBACK_CAN:
            raise ValueError(f"--speedup needs a virtual CAN bus, not {args.can_interface!r}")
    if not 0.0 <= args.loss <= 1.0:
        raise ValueError(f"--loss must be within [0, 1], got {args.loss}")
    if not 0.0 < args.slip <= 1.0:
        raise ValueError(f"--slip must be within (0, 1], got {args.slip}")
    limits = RoverLimits(args.max_speed, args.max_accel, args.max_yaw_rate, args.max_yaw_accel)
    sensor = SensorModel(args.noise[0], args.noise[1], args.heading_bias, args.latency, args.loss)
    plant = PlantConfig(RoverParams(lag_k=args.lag_k, limits=limits), args.physics_hz,
                        args.start, args.slip, sensor, args.seed,
                        Steering(args.steering, min_turn_radius_m=args.min_turn_radius))
    vehicle = None
    if mavlink_url is not None:
        key = read_signing_key(args.signing_key) if args.signing_key is not None else None
        vehicle = VehicleConfig(
            url=mavlink_url.pymavlink, sysid=args.sysid, home_lat_deg=args.home[0],
            home_lon_deg=args.home[1], wp_speed_mps=args.wp_speed, arm_delay_s=args.arm_delay,
            origin_delay_s=args.origin_delay, mode_reset_s=args.mode_reset, signing_key=key,
            sched_loop_rate_hz=args.sched_loop_rate,
        )
    can = None
    if args.can_interface is not None:
        can = CanOptions(args.can_interface, args.can_channel, args.dbc, args.can_pose_hz)
    faults = FaultSchedule.load(args.faults) if args.faults is not None else FaultSchedule()
    return SimOptions(plant, vehicle, can, args.boot_mode, faults, args.speedup, args.duration,
                      args.log)


async def _serve(sim: Simulator) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await sim.run(stop)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack sim``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        options = options_from_args(args)
    except (ValueError, FaultFileError) as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return 2
    try:
        sim = Simulator(options)
    except (ValueError, OSError) as exc:
        print(f"neurotrack {command}: {exc}", file=sys.stderr)
        return 1
    links = ", ".join(
        part for part in (
            f"MAVLink {options.vehicle.url}" if options.vehicle else "",
            f"CAN {options.can.interface}:{options.can.channel}" if options.can else "",
        ) if part
    )
    print(f"neurotrack {command}: {links}; speedup {options.speedup:g}x; physics "
          f"{options.plant.physics_hz:g} Hz; log {options.log_path or '-'}",
          file=sys.stderr, flush=True)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"neurotrack {command}: %(message)s")
    if args.verbose:
        logging.getLogger("neurotrack.sim").setLevel(logging.DEBUG)
    asyncio.run(_serve(sim))
    print(f"neurotrack {command}: stopped at t={sim.end_s or 0.0:.3f} s after "
          f"{sim.plant.step_count} physics steps", file=sys.stderr, flush=True)
    return 0
