"""SITL: the real daemon drives a mission on the real simulator over UDP (processes).

The mission is uploaded over the daemon's GCS link with the project's own mission
client (MISSION_COUNT / REQUEST_INT / ITEM_INT / ACK), then the simulator's
ground-truth log is judged: every waypoint passed within 0.5 m, every command
within the daemon's limits, the stop at the last waypoint.
"""

from __future__ import annotations

import math
import time

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.mission.client import UploadTransfer, run_transfer

from tests.ardupilot.judge import cross_track_m, rms
from tests.small_missions import SMALL_MISSION_CONFIG

from .conftest import Sitl, TruthRow, closest_approach_m, local_items, read_runlog, read_truth

pytestmark = pytest.mark.sitl

MISSION = [(5.0, 0.0), (5.0, 5.0), (0.0, 5.0), (0.0, 1.0)]  # a square, left turns
WAYPOINT_TOLERANCE_M = 0.5


def _upload(sitl: Sitl, points: list[tuple[float, float]]) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sitl.gcs_port}", source_system=255,
                                      source_component=190)
    try:
        transfer = UploadTransfer(local_items(points), send=conn.mav.send, clock=time.monotonic)
        outcome = run_transfer(conn, transfer)
    finally:
        conn.close()
    assert outcome.ok, outcome.reason


def _drive(sitl: Sitl, points: list[tuple[float, float]], *, duration_s: float,
           tolerance_m: float, config: str | None = None,
           sim_args: tuple[str, ...] = (), faults: str | None = None) -> list[TruthRow]:
    """The daemon (--auto-engage) drives ``points`` uploaded over its GCS link on our
    simulator; every waypoint passed within ``tolerance_m``, the daemon exits 0."""
    sitl.start_daemon("--auto-engage", config=config)
    sitl.start_sim(*sim_args, duration_s=duration_s, faults=faults)
    sitl.wait_for(lambda: "event=ready" in sitl.daemon_text(), "daemon ready", proc=sitl.daemon)
    _upload(sitl, points)
    truth = sitl.wait_sim()
    status, _ = sitl.stop_daemon()
    assert status == 0
    for wx, wy in points:
        assert closest_approach_m(truth, wx, wy) < tolerance_m, (wx, wy)
    return truth


def _commands_within_limits(truth: list[TruthRow]) -> None:
    limits = load_config().limits
    assert max(abs(r.v_cmd) for r in truth) <= limits.max_speed_mps + 1e-9
    assert max(abs(r.w_cmd) for r in truth) <= limits.max_yaw_rate_rad_s + 1e-9
    assert all(math.isfinite(r.v_cmd) and math.isfinite(r.w_cmd) for r in truth)


def test_an_uploaded_four_waypoint_mission_is_driven_to_the_end_within_half_a_metre(
        sitl: Sitl) -> None:
    truth = _drive(sitl, MISSION, duration_s=45.0, tolerance_m=WAYPOINT_TOLERANCE_M,
                   config=SMALL_MISSION_CONFIG)
    _commands_within_limits(truth)
    moving = [r for r in truth if abs(r.v) > 0.05]
    assert moving, "the rover never moved"
    end = truth[-1]
    assert math.hypot(end.x - 0.0, end.y - 1.0) < 0.3
    assert abs(end.v) < 0.01
    assert "event=mission_loaded waypoints=4" in sitl.daemon_text()
    runlog = read_runlog(sitl.state_dir)
    assert {"tracking", "holding"} <= {row["state"] for row in runlog}


def _moving(sitl: Sitl) -> bool:
    if not sitl.truth_path.exists():
        return False
    try:
        rows = read_truth(sitl.truth_path)
    except (ValueError, KeyError):
        return False  # a row half-written
    return any(r.v > 0.4 for r in rows)


def test_sigterm_streams_zero_setpoints_to_the_rover_and_exits_0_within_1_s(
        sitl: Sitl) -> None:
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([(30.0, 0.0)])
    sitl.start_sim(duration_s=30.0)
    sitl.wait_for(lambda: _moving(sitl), "rover moving", proc=sitl.daemon, timeout_s=60.0)
    status, took_s = sitl.stop_daemon()
    sim_log_at_exit = (sitl.tmp / "sim.log").read_text()
    assert status == 0
    assert took_s < 1.0
    truth = sitl.wait_sim()
    last_moving = max(i for i, r in enumerate(truth) if r.v_cmd != 0.0)
    # The zero came from the daemon, not from the vehicle's own 3 s setpoint timeout:
    # the last non-zero command was still changing (the tracker's output) right before.
    held = [r for r in truth[:last_moving + 1] if r.v_cmd == truth[last_moving].v_cmd]
    held_s = truth[last_moving].t - held[0].t if held else 0.0
    assert held_s < 0.5, f"the last motion command was held {held_s:.2f} s: zeros never came"
    assert all(r.v_cmd == 0.0 for r in truth[last_moving + 1:])
    # ArduPilot (mode_guided.cpp) says "target not received" 3 s after the last
    # setpoint, zero or not, so after the daemon has exited it is expected. What the
    # daemon answers for: no such text while it ran, none within 3 s of its first zero.
    assert "target not received" not in sim_log_at_exit
    assert last_moving + 1 < len(truth), "no zero command reached the rover"
    first_zero_t = truth[last_moving + 1].t
    timeouts = [float(line.split("t=")[1].split()[0])
                for line in (sitl.tmp / "sim.log").read_text().splitlines()
                if "target not received" in line]
    assert all(t >= first_zero_t + 3.0 - 0.01 for t in timeouts), (first_zero_t, timeouts)
    assert abs(truth[-1].v) < 0.01
    assert "event=stopped zero_setpoints=" in sitl.daemon_text()


def _drive_a_car_facing_north(sitl: Sitl, square: list[tuple[float, float]],
                              duration_s: float) -> list[TruthRow]:
    """``square`` on our simulator's car, which starts at the origin facing north."""
    return _drive(sitl, square, duration_s=duration_s, tolerance_m=0.3,
                  sim_args=("--steering", "car", "--start", f"0,0,{math.pi / 2}"))


def test_stock_config_drives_a_car_whose_first_leg_is_not_ahead_forward_through_every_waypoint(
        sitl: Sitl) -> None:
    # Issue 8's deadlock, on our simulator: a car (it cannot turn in place, and a zero
    # target under 0.1 m/s coasts) facing north with its first leg east. The daemon
    # reads "car" from the simulator's servo functions and plans a forward S onto the leg.
    # Legs of 15 m: the stock car corner passes through its waypoint on a leg of about
    # 10 m or more after the S (tests/small_missions.py).
    square = [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0), (0.0, 0.0)]
    truth = _drive_a_car_facing_north(sitl, square, duration_s=95.0)
    assert "event=steering_detected kind=car" in sitl.daemon_text()
    assert min(r.v for r in truth) > -0.01, "a forward start: no reversing"
    end = truth[-1]
    assert math.hypot(end.x, end.y) < 0.3
    assert abs(end.v) < 0.01


def test_stock_config_backs_a_car_whose_first_leg_is_behind_it_round_onto_the_leg(
        sitl: Sitl) -> None:
    # The first leg straight behind a car (facing north, leg south): it backs up along
    # an arc (a three-point turn), then rejoins the leg, instead of looping out ahead.
    square = [(0.0, -15.0), (15.0, -15.0), (15.0, 0.0), (0.0, 0.0)]  # from home, as uploaded
    truth = _drive_a_car_facing_north(sitl, square, duration_s=100.0)
    assert "event=reverse_start " in sitl.daemon_text()
    backing = [r for r in truth if r.v < -0.05]
    assert backing, "it never backed up"
    assert max(r.t for r in backing) < min(r.t for r in truth if r.v > 0.05)
    # The start stays within about the arc's radius of the leg (the forward loop went
    # out 2 m and more ahead of the rover, to the north).
    start = [r for r in truth if r.y > -5.0 and r.t < 30.0]
    assert max(abs(r.x) for r in start) < 1.4
    assert max(r.y for r in start) < 0.3
    # ... and it is back on the leg 3 m down it, not heading for the first waypoint
    # along a diagonal from where it stopped backing.
    on_leg = [r for r in truth if -9.0 < r.y < -3.0 and r.t < 40.0]  # before the swerve
    assert max(abs(r.x) for r in on_leg) < 0.1
    end = truth[-1]
    assert math.hypot(end.x, end.y) < 0.3


def test_a_pose_gap_every_1_7_s_does_not_throw_a_skid_at_2_m_s_off_its_square(
        sitl: Sitl) -> None:
    # 0.2 s without a pose, 30 times (not yet stale: the last command is held). The
    # reference keeps the mission's time through each gap; frozen, it fell 0.2 s behind
    # the rover every time: 0.406 m RMS, 1.33 m at worst, 2.8 m short of the end at 60 s
    # (0.047 and 0.13 m now). On ArduPilot's skid, one such gap before a corner made it
    # ring through the corner.
    config = "path:\n  cruise_speed_mps: 2.0\n  max_lead_m: 5.2\nlimits:\n  max_speed_mps: 2.0\n"
    square = [(0.0, 20.0), (20.0, 20.0), (20.0, 0.0), (0.0, 0.0)]  # from home, facing north
    gaps = "".join(f"  - {{fault: pose_dropout, at_s: {4.0 + 1.7 * k:.2f}, duration_s: 0.2}}\n"
                   for k in range(30))
    truth = _drive(sitl, square, duration_s=60.0, tolerance_m=0.3, config=config,
                   sim_args=("--steering", "skid", "--start", f"0,0,{math.pi / 2}"),
                   faults="faults:\n" + gaps)
    off = [cross_track_m(r.x, r.y, [(0.0, 0.0), *square]) for r in truth if abs(r.v) > 0.05]
    assert rms(off) < 0.1
    assert max(off) < 0.3
    end = truth[-1]
    assert math.hypot(end.x, end.y) < 0.3
