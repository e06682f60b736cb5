"""SITL: every arrow of the safety state machine, driven by simulator faults.

The real daemon and the real simulator run as processes over UDP; the faults are
the simulator's own fault script (times in simulated seconds), and the verdicts
come from the simulator's ground-truth log (what the rover really did) and the
daemon's run log (what it decided). Each mission is uploaded once the daemon is
up, before the simulator starts, so tracking begins a few simulated seconds after
the simulator does (auto-engage: GUIDED + arm) and the faults at 9 s hit a rover
at cruise speed.
"""

from __future__ import annotations

import itertools
import math

import pytest
from neurotrack.service.config import load_config

from . import faultmatrix
from .conftest import (
    Sitl,
    TruthRow,
    closest_approach_m,
    read_runlog,
    read_runlogs,
    states_in_order,
)

pytestmark = pytest.mark.sitl

FAULT_AT_S = 9.0
DEFAULTS = load_config()
POSE_TIMEOUT_S = DEFAULTS.safety.pose_timeout_s
DECEL_MPS2 = DEFAULTS.limits.max_accel_mps2
ACCEL_MPS2 = DEFAULTS.limits.max_accel_mps2
TICK_S = 1.0 / DEFAULTS.loop.rate_hz
# Latency allowance on top of the designed stopping time: one control tick, the
# loopback link, and scheduling under --speedup on a loaded machine [sim s].
LATENCY_S = 0.15
# The simulated actuators lag their command (first order, k = 10 /s): true speed
# is within 2 % of a zero command after 0.4 s.
LAG_S = 0.4


def _at(truth: list[TruthRow], t: float) -> TruthRow:
    return next(r for r in truth if r.t >= t)


def _stop_time(truth: list[TruthRow], after_s: float, *, column: str = "v_cmd",
               eps: float = 1e-9) -> float:
    """When the given speed column first reaches |x| <= eps after ``after_s``."""
    return next(r.t for r in truth if r.t >= after_s and abs(getattr(r, column)) <= eps)


# The run log keeps 6 significant digits, the wire a float32: the same command, told apart
# from the next one (a ramp step is >= 1e-3 m/s) by far more than this.
SAME_COMMAND = 2e-6


def _decided(runlog: list[dict[str, str]]) -> list[tuple[float, float, float]]:
    """The daemon's commands, one per tick: (the tick's deadline on the daemon clock, v, w).

    Deadlines (t - jitter_s), not wake-up times: the limits apply per control period
    (the grid may shift a little to meet the poses, hence the rounding to whole ticks
    in :func:`_assert_no_jumps`).
    """
    return [(float(r["t"]) - float(r["jitter_s"] or 0.0), float(r["v_cmd"]), float(r["w_cmd"]))
            for r in runlog]


def _same(decided: tuple[float, float, float], v: float, w: float) -> bool:
    return abs(decided[1] - v) <= SAME_COMMAND and abs(decided[2] - w) <= SAME_COMMAND


# How much later than the first motion command any command may reach the rover [sim s]:
# the daemon's and the simulator's clocks are matched on that first command, so this is
# the spread of delivery delays, on a loaded machine too. It is short against the seconds
# between the ramp-up and a fault, so a command is looked for only among the ticks around
# the time the rover got it: cruise and ramp speeds recur within SAME_COMMAND over a run,
# and matching a stop-ramp step to a tick seconds earlier once failed a fresh clone's CI.
MATCH_WINDOW_S = 0.5


def _clock_offset(truth: list[TruthRow], decided: list[tuple[float, float, float]]) -> float:
    """Simulator time minus daemon time [s], from the first motion command the rover got
    (a start from rest: its speed is met once early in a run) and the tick that decided it;
    it includes that command's delivery delay (>= 0)."""
    first = next(r for r in truth if r.v_cmd != 0.0)
    tick = next((d for d in decided if _same(d, first.v_cmd, first.w_cmd)), None)
    assert tick is not None, f"the rover got {first}, which the daemon never sent"
    return first.t - tick[0]


def _assert_no_jumps(truth: list[TruthRow], runlog: list[dict[str, str]], start_s: float,
                     end_s: float) -> None:
    """Between ``start_s`` and ``end_s`` (simulator time) every command the rover got is
    one the daemon decided around then, and the daemon's commands over that time change
    no more per tick than the limits allow (so neither can any two the rover got).

    The limits are judged on the daemon's own ticks (deadlines from its run log, rounded
    to whole ticks: the grid may shift a little to meet the poses), not on when commands
    reached the rover: under load two commands a tick apart can arrive within one physics
    step, and a command can be overtaken by the next.
    """
    decided = _decided(runlog)
    offset_s = _clock_offset(truth, decided)
    window = [d for d in decided if start_s - offset_s - MATCH_WINDOW_S <= d[0]
              <= end_s - offset_s + MATCH_WINDOW_S]
    assert window, f"no daemon tick between {start_s} and {end_s} s (offset {offset_s:.3f} s)"
    # Exact zeros are exempt from the match: a held rover's ticks are logged at 1 Hz
    # (the run log at rest, issue 9 item 5), so the zero it got may have no logged tick
    # within the match window; the tests assert the holding zeros themselves.
    got = {(r.v_cmd, r.w_cmd): r.t for r in reversed(truth)
           if start_s <= r.t <= end_s and (r.v_cmd, r.w_cmd) != (0.0, 0.0)}
    for (v, w), t in got.items():
        assert any(_same(d, v, w) for d in window), (
            f"the rover got ({v}, {w}) at t={t:.3f} s, which the daemon did not send then")
    for a, b in itertools.pairwise(window):
        elapsed_s = max(1, round((b[0] - a[0]) / TICK_S)) * TICK_S
        assert abs(b[1] - a[1]) <= ACCEL_MPS2 * elapsed_s + 1e-5, (a, b, elapsed_s)
        assert abs(b[2] - a[2]) <= (DEFAULTS.limits.max_yaw_accel_rad_s2 * elapsed_s
                                    + 1e-5), (a, b, elapsed_s)


def _first_zero(truth: list[TruthRow], after_s: float) -> float:
    """When the rover first got an exact zero command after ``after_s``.

    The verdicts that follow start there, not a fixed number of ticks after the last
    ramp step: under load the zero can reach the rover more than a tick after it.
    """
    return next(r.t for r in truth if r.t >= after_s and r.v_cmd == 0.0 and r.w_cmd == 0.0)


def _assert_stops_in_time(truth: list[TruthRow], runlog: list[dict[str, str]],
                          fault_s: float) -> float:
    v0 = _at(truth, fault_s).v_cmd
    assert v0 > 0.4, f"the rover was not moving at the fault ({v0:.2f} m/s)"
    budget_s = POSE_TIMEOUT_S + v0 / DECEL_MPS2 + LATENCY_S
    # 0.02 m/s: the last ramp step, or a restart's first command if the zero itself
    # was overtaken by the next setpoint within one physics step.
    stopped_cmd = _stop_time(truth, fault_s, eps=0.02)
    assert stopped_cmd - fault_s <= budget_s, (stopped_cmd - fault_s, budget_s)
    stopped_true = _stop_time(truth, fault_s, column="v", eps=0.02)
    assert stopped_true - fault_s <= budget_s + LAG_S
    _assert_no_jumps(truth, runlog, fault_s, stopped_cmd)  # a ramp, not a slam
    return stopped_cmd


def test_pose_dropout_stops_holds_and_resumes_from_rest_without_a_jump(sitl: Sitl) -> None:
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([(25.0, 0.0)])
    sitl.start_sim(duration_s=17.0, faults=(
        f"faults:\n  - {{fault: pose_dropout, at_s: {FAULT_AT_S}, duration_s: 2.0}}\n"))
    truth = sitl.wait_sim()
    assert sitl.stop_daemon()[0] == 0
    runlog = read_runlog(sitl.state_dir)
    stopped = _assert_stops_in_time(truth, runlog, FAULT_AT_S)
    held = [r for r in truth if _first_zero(truth, stopped) <= r.t <= FAULT_AT_S + 2.0]
    assert held
    assert all(r.v_cmd == 0.0 and r.w_cmd == 0.0 for r in held)  # holding: zeros streamed
    resumed = [r for r in truth if r.t > FAULT_AT_S + 2.0 and r.v_cmd > 0.0]
    assert resumed, "the rover did not resume when the pose came back"
    assert resumed[0].v_cmd < 0.05, "resume must start from rest"
    _assert_no_jumps(truth, runlog, FAULT_AT_S + 2.0, truth[-1].t)
    assert max(r.v_cmd for r in resumed) > 0.4
    order = states_in_order(runlog)
    assert "tracking,stopping,holding,tracking" in ",".join(order)


def test_pilot_leaving_guided_goes_idle_at_once_and_is_never_re_engaged(sitl: Sitl) -> None:
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([(25.0, 0.0)])
    sitl.start_sim(duration_s=14.0, faults=(
        f"faults:\n  - {{fault: mode_change, at_s: {FAULT_AT_S}, mode: MANUAL}}\n"))
    truth = sitl.wait_sim()
    assert _at(truth, FAULT_AT_S - 0.1).mode == "GUIDED"
    after = [r for r in truth if r.t >= FAULT_AT_S]
    assert all(r.mode == "MANUAL" for r in after), "the daemon switched the pilot's mode back"
    assert sitl.stop_daemon()[0] == 0
    runlog = read_runlog(sitl.state_dir)
    order = states_in_order(runlog)
    # Straight from tracking to idle, and never engaged again: after that only idle, or
    # waiting (the simulator ends before the daemon is stopped; on a loaded machine a
    # late heartbeat can also make it wait for the vehicle, then see it idle again).
    assert "tracking" in order, order
    after = order[len(order) - order[::-1].index("tracking"):]
    assert after[:1] == ["idle"], order
    assert set(after) <= {"idle", "waiting"}, order
    first_idle = max(i for i, row in enumerate(runlog) if row["state"] == "tracking") + 1
    assert all(float(row["v_cmd"]) == 0.0 and float(row["w_cmd"]) == 0.0
               for row in runlog[first_idle:]), "motion commanded after leaving GUIDED"
    assert "vehicle in MANUAL, not GUIDED" in sitl.daemon_text()


def test_autopilot_reboot_stops_then_auto_engage_resumes_and_finishes(sitl: Sitl) -> None:
    end = (14.0, 0.0)
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([end])
    sitl.start_sim(duration_s=36.0, faults=(
        f"faults:\n  - {{fault: reboot, at_s: {FAULT_AT_S}, downtime_s: 2.0}}\n"))
    truth = sitl.wait_sim()
    during = [r for r in truth if FAULT_AT_S + 0.1 <= r.t <= FAULT_AT_S + 2.0]
    assert during
    assert not any(r.armed for r in during)
    assert all(r.v_cmd == 0.0 for r in during)
    assert any(r.armed and r.mode == "GUIDED" for r in truth if r.t > FAULT_AT_S + 2.0)
    assert closest_approach_m(truth, *end) < 0.3
    assert abs(truth[-1].v) < 0.01
    # At rest on the end, not past it: the rebooted autopilot's EKF origin is where
    # the rover stood (the simulator's rule, a real ArduPilot's), so the mission's
    # local metres had to move with it (docs/MISSIONS.md, "Conversion").
    assert math.hypot(truth[-1].x - end[0], truth[-1].y - end[1]) < 0.3, truth[-1]
    assert "event=mission_reconverted" in sitl.daemon_text()
    assert sitl.stop_daemon()[0] == 0
    row = faultmatrix.measure("autopilot reboot mid-mission (2 s down)", "udp", truth,
                              read_runlogs(sitl.state_dir), FAULT_AT_S, FAULT_AT_S + 2.0,
                              note="recovery: autopilot back to first motion (auto-engage)")
    assert row.over_limit == 0
    assert row.non_finite == 0
    assert "event=vehicle_rebooted" in sitl.daemon_text()
    order = states_in_order(read_runlog(sitl.state_dir))
    assert "tracking" in order[order.index("idle", 2):], order


def test_a_pose_jump_is_rejected_and_the_rover_stops_instead_of_chasing_it(sitl: Sitl) -> None:
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([(25.0, 0.0)])
    sitl.start_sim(duration_s=17.0, faults=(
        f"faults:\n  - {{fault: pose_jump, at_s: {FAULT_AT_S}, dx_m: 0.0, dy_m: 3.0,"
        " dtheta_rad: 0.0, duration_s: 2.0}\n"))
    truth = sitl.wait_sim()
    assert sitl.stop_daemon()[0] == 0
    runlog = read_runlog(sitl.state_dir)
    _assert_stops_in_time(truth, runlog, FAULT_AT_S)
    assert max(abs(r.y) for r in truth) < 0.15, "the rover chased the glitch sideways"
    assert any(r.v_cmd > 0.3 for r in truth if r.t > FAULT_AT_S + 3.0), "no resume"
    assert "event=pose_rejected reason='pose jumped" in sitl.daemon_text()
    order = states_in_order(runlog)
    assert "tracking,stopping,holding,tracking" in ",".join(order)


def test_cross_track_beyond_the_abort_distance_stops_and_reports(sitl: Sitl) -> None:
    # A lasting 3.5 m glitch: rejected, then (after reanchor_after_s of silence)
    # accepted as a new anchor 3.5 m off the path, more than abort_distance_m.
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([(25.0, 0.0)])
    sitl.start_sim(duration_s=9.0 + DEFAULTS.safety.reanchor_after_s + 4.0, faults=(
        f"faults:\n  - {{fault: pose_jump, at_s: {FAULT_AT_S}, dx_m: 0.0, dy_m: 3.5,"
        " dtheta_rad: 0.0, duration_s: 60.0}\n"))  # outlasts the run (see the report)
    truth = sitl.wait_sim()
    assert sitl.stop_daemon()[0] == 0
    runlog = read_runlog(sitl.state_dir)
    stopped = _assert_stops_in_time(truth, runlog, FAULT_AT_S)
    zero_s = _first_zero(truth, stopped)
    assert all(r.v_cmd == 0.0 and r.w_cmd == 0.0 for r in truth if r.t >= zero_s)
    text = sitl.daemon_text()
    assert "cross-track error beyond abort distance: 3.5" in text
    assert runlog[-1]["state"] in ("holding", "idle", "waiting")  # the sim ends first
    assert math.isclose(float(runlog[-1]["v_cmd"]), 0.0)
