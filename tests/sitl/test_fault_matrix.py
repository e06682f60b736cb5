"""The fault matrix (issue 9 item 6): the real daemon against the simulator, one test a row.

Each test runs ``neurotrack run`` and ``neurotrack sim`` as processes, over real UDP,
TCP, or a pseudo-terminal "cable" (tests/ptycable.py, bridged to the simulator's UDP
by a relay that can pull it), injects one fault, and judges what the simulated rover
really did (its ground-truth log) and what the daemon decided (its run logs). Every
row is measured the same way (tests/sitl/faultmatrix.py: stop distance and time,
recovery time, commands over limit, non-finite commands) and printed in the session's
summary; ``pytest tests/sitl -k "fault_matrix or autopilot_reboot" --fault-matrix=PATH``
writes the table docs/RELIABILITY.md shows.

Times are simulated seconds (the simulator's clock, read from its own frames by the
relay or tap), and every wait polls with a real-time deadline, so a loaded machine
only makes the runs slower, not the verdicts different. The row "autopilot reboot
mid-mission" is tests/sitl/test_sitl_state_machine.py's reboot test, measured there.
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import time
from collections.abc import Callable, Iterator

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.mission.client import DownloadTransfer, UploadTransfer, run_transfer
from neurotrack.service.mission.store import MissionStore
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.ptycable import CableRelay, PtyCable, cable_folder, can_make_cables

from . import faultmatrix
from .conftest import (
    STARTUP_TIMEOUT_S,
    Sitl,
    TruthRow,
    _terminate,
    closest_approach_m,
    local_items,
    read_runlogs,
    read_truth,
)

pytestmark = pytest.mark.sitl

DEFAULTS = load_config()
FAULT_AT_S = 8.0  # the rover is at cruise speed by then [sim s]
END = (14.0, 0.0)  # a straight mission east [m, ENU]
GUIDED_TIMEOUT_S = 3.0  # the autopilot stops a rover whose setpoints stop (ArduPilot's, the sim's)
# How far past the end of a fault the rover may go on with the last setpoint: the
# simulator's first-order lag (0.4 s to 2 %) and the loopback under --speedup [sim s].
LAG_S = 0.6
RESUME_WITHIN_S = 2.0  # tracking resumes within 2 s of the link's return (the issue)
needs_cables = pytest.mark.skipif(not can_make_cables(), reason="needs /dev/shm and ptys")


def _until_clock(clock: Callable[[], float | None], t_s: float, what: str,
                 timeout_s: float = STARTUP_TIMEOUT_S) -> float:
    """Wait (real-time deadline) until the simulator's clock reaches ``t_s``; returns it."""
    deadline = time.monotonic() + timeout_s
    while (now := clock()) is None or now < t_s:
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: the simulator's clock did not reach {t_s} s (at {now})")
        time.sleep(0.005)
    return now


def _finish_mission(sitl: Sitl) -> list[TruthRow]:
    """Wait (real-time deadline) for the daemon to report the mission complete, stop both
    processes, and return the ground truth."""
    sitl.wait_for(lambda: "reason='mission complete'" in sitl.daemon_text(),
                  "the mission finished", proc=sitl.daemon, timeout_s=120.0)
    assert sitl.stop_daemon()[0] == 0
    _terminate(sitl.sim)
    return read_truth(sitl.truth_path)


@pytest.fixture
def cable() -> Iterator[PtyCable]:
    with cable_folder() as folder:
        made = PtyCable(folder / "ttyACM0")
        yield made
        made.close()


@pytest.fixture
def relay(cable: PtyCable) -> Iterator[CableRelay]:
    bridge = CableRelay(cable)
    bridge.start()
    yield bridge
    bridge.close()


def _moved_m(truth: list[TruthRow], start_s: float, end_s: float) -> float:
    rows = [r for r in truth if start_s <= r.t <= end_s]
    return sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in itertools.pairwise(rows))


# --- serial cable pulled, then back -------------------------------------------------------


@needs_cables
@pytest.mark.parametrize("pull_s", [0.2, 2.0, 20.0])
def test_a_pulled_serial_cable_costs_no_surprise_and_tracking_resumes_within_2_s(
        sitl: Sitl, cable: PtyCable, relay: CableRelay, pull_s: float) -> None:
    cable.plug()
    sitl.link = f"{cable.path},115200"
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([END])
    sitl.start_sim(duration_s=600.0, mavlink=f"udpout:127.0.0.1:{relay.port}")
    clock = lambda: relay.peer_clock_s  # noqa: E731
    pulled = _until_clock(clock, FAULT_AT_S, "pull")
    cable.unplug()
    back = _until_clock(clock, pulled + pull_s, "replug")
    cable.plug()
    truth = _finish_mission(sitl)
    row = faultmatrix.measure(f"serial cable pulled {pull_s:g} s", "pty", truth,
                              read_runlogs(sitl.state_dir), pulled, back,
                              note="the autopilot keeps the last setpoint up to its 3 s timeout")
    v0 = faultmatrix.at(truth, pulled).v
    assert v0 > 0.4, f"the rover was not moving at the pull ({v0:.2f} m/s)"
    # Nothing reaches the rover while the cable is out: it goes on with the last
    # setpoint until the autopilot's own timeout stops it, never further.
    assert _moved_m(truth, pulled, back) <= v0 * (min(pull_s, GUIDED_TIMEOUT_S) + LAG_S) + 0.1
    if pull_s > GUIDED_TIMEOUT_S + 1.0:
        assert all(abs(r.v) < faultmatrix.AT_REST_MPS for r in truth
                   if pulled + GUIDED_TIMEOUT_S + 1.0 <= r.t <= back)
    assert row.recovery_s is not None, "tracking never resumed"
    assert row.recovery_s <= RESUME_WITHIN_S, row
    assert closest_approach_m(truth, *END) < 0.3, "the mission was not finished"
    assert row.over_limit == 0
    assert row.non_finite == 0
    text = sitl.daemon_text()
    if pull_s >= 2.0:
        assert "event=link_up" in text
        assert text.count("event=link_down") == 1, "one outage, logged once"


@needs_cables
def test_a_device_absent_for_30_s_at_start_is_waited_for_and_then_driven(
        sitl: Sitl, cable: PtyCable, relay: CableRelay) -> None:
    # The device path names a pty that does not exist yet (opening it fails with ENOENT,
    # as for an autopilot not yet enumerated); plugging the cable makes it appear.
    cable.path.symlink_to("/dev/pts/999999")
    sitl.link = f"{cable.path},115200"
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([END])  # the ground station is served while the daemon waits
    sitl.start_sim(duration_s=600.0, mavlink=f"udpout:127.0.0.1:{relay.port}")
    began = time.monotonic()
    clock = lambda: relay.peer_clock_s  # noqa: E731
    back = _until_clock(clock, 30.0, "device appears", timeout_s=120.0)
    assert sitl.daemon is not None
    assert sitl.daemon.poll() is None, "the daemon exited while the device was absent"
    absent_real_s = time.monotonic() - began
    cable.plug()
    truth = _finish_mission(sitl)
    row = faultmatrix.measure("serial device absent 30 s at start", "pty", truth,
                              read_runlogs(sitl.state_dir), 0.0, back,
                              note="recovery: device appears to first motion (auto-engage: "
                                   "GUIDED, arm, path)", stops=False)
    assert all(r.v == 0.0 and r.v_cmd == 0.0 for r in truth if r.t < back)
    # The start-up of an autopilot first heard: its 1 Hz HEARTBEAT, the stream requests,
    # GUIDED and arm each confirmed from a HEARTBEAT, the path from rest.
    assert row.recovery_s is not None, "never driven once the device appeared"
    assert row.recovery_s <= 10.0, row
    assert closest_approach_m(truth, *END) < 0.3
    assert row.over_limit == 0
    assert row.non_finite == 0
    text = sitl.daemon_text()
    assert text.count("event=link_down") == 1, "the absent device is logged once"
    # ... then every 30 s (real time) with the elapsed time
    assert text.count("event=link_still_down") <= absent_real_s // 30.0 + 1
    states = [line for line in text.splitlines() if "event=state " in line]
    assert sum(f"(link: device {cable.path} absent)" in line for line in states) == 1
    assert "event=link_up" in text


# --- autopilot over TCP restarted ---------------------------------------------------------


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def test_a_restarted_tcp_autopilot_is_reconnected_and_the_mission_goes_on(sitl: Sitl) -> None:
    port = _free_tcp_port()
    sitl.link = f"tcp:127.0.0.1:{port}"
    sitl.start_daemon("--auto-engage")
    end = (16.0, 0.0)
    sitl.upload_mission([end])
    listen = f"tcpin:127.0.0.1:{port}"
    sitl.start_sim(duration_s=120.0, mavlink=listen)
    sitl.wait_for(lambda: sitl._truth_reached(FAULT_AT_S), "first autopilot at cruise",
                  proc=sitl.daemon)
    _terminate(sitl.sim)  # the autopilot process goes away, its rover with it
    first = read_truth(sitl.truth_path)
    last = first[-1]
    assert last.v > 0.4, "the rover was not moving when the autopilot went away"
    sitl.truth_path.rename(sitl.tmp / "truth-before.csv")
    # The autopilot comes back where its rover stopped (a restarted ArduPilot does not
    # move the rover: it boots disarmed, in its boot mode).
    sitl.start_sim("--start", f"{last.x:.4f},{last.y:.4f},{last.theta:.5f}",
                   duration_s=600.0, mavlink=listen)
    truth = _finish_mission(sitl)
    row = faultmatrix.measure("TCP autopilot restarted", "tcp", truth,
                              read_runlogs(sitl.state_dir), 0.0, 0.0,
                              note="recovery on the new autopilot's clock: its boot to "
                                   "first motion (its rover boots at rest, disarmed)",
                              speed_at_fault_mps=last.v, stops=False)
    assert all(r.v_cmd == 0.0 for r in truth if not (r.armed and r.mode == "GUIDED"))
    assert row.recovery_s is not None, "never driven by the restarted autopilot"
    assert closest_approach_m(truth, *end) < 0.3, "the mission was not finished"
    assert row.over_limit == 0
    assert faultmatrix.over_limits(first, []) == 0
    assert row.non_finite == 0
    text = sitl.daemon_text()
    assert "event=vehicle_rebooted" in text
    assert text.count("event=link_up") >= 1


# --- the daemon restarted under a rover left GUIDED and armed -----------------------------

# A square that comes back towards its start (ENU). The first daemon is stopped on the
# last leg, heading south: resuming goes on down that leg; restarting drives back to the
# first waypoint, (4, 0), a 125 deg corner there (cut by the corner radius), and round.
LEGS = [(4.0, 0.0), (4.0, 4.0), (0.0, 4.0), (0.0, 1.0)]
STOP_BELOW_Y = 2.8  # on the last leg [m]
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
ROVER_HOLD, ROVER_GUIDED = 4, 15


def _set_mode(custom_mode: int) -> bytes:
    gcs = mavlink2.MAVLink(None, 255, 190)
    return bytes(gcs.set_mode_encode(1, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode).pack(gcs))


@pytest.mark.parametrize("on_start", ["hold", "resume", "restart"])
def test_a_daemon_restarted_under_a_guided_armed_rover_moves_it_only_once_engaged(
        sitl: Sitl, on_start: str) -> None:
    tap = faultmatrix.UdpTap(sitl.link_port)
    tap.start()
    try:
        _restart_under_guided_rover(sitl, tap, on_start)
    finally:
        tap.close()


def _restart_under_guided_rover(sitl: Sitl, tap: faultmatrix.UdpTap, on_start: str) -> None:
    config = f"mission:\n  on_start: {on_start}\n"
    sitl.start_daemon("--auto-engage", config=config)
    sitl.upload_mission(LEGS)
    sitl.start_sim(duration_s=200.0, mavlink=f"udpout:127.0.0.1:{tap.port}")
    clock = lambda: tap.sim_clock_s  # noqa: E731
    # Stop the first daemon on the last leg, 1.2 m down it.
    corner = []

    def on_last_leg() -> bool:
        if tap.sim_enu is None:
            return False
        x, y = tap.sim_enu
        if not corner and math.hypot(x - LEGS[2][0], y - LEGS[2][1]) < 0.8:
            corner.append(True)
        return bool(corner) and y < STOP_BELOW_Y

    sitl.wait_for(on_last_leg, "the rover on the last leg", proc=sitl.daemon, timeout_s=90.0)
    stopped = clock()
    assert stopped is not None
    assert sitl.stop_daemon()[0] == 0  # zeros streamed: the rover stops, GUIDED and armed
    sitl.daemon_log.rename(sitl.tmp / "daemon-before.log")
    sitl.start_daemon(config=config)  # without --auto-engage
    sitl.wait_for(lambda: "already GUIDED and armed when the daemon started" in
                  sitl.daemon_text(), "the restarted daemon up", proc=sitl.daemon)
    up = _until_clock(clock, 0.0, "daemon up")
    quiet_until = _until_clock(clock, up + 6.0, "six seconds without an engage")
    tap.to_sim(_set_mode(ROVER_HOLD))  # the operator engages: another mode, then GUIDED
    _until_clock(clock, quiet_until + 1.0, "HOLD for a second")
    tap.to_sim(_set_mode(ROVER_GUIDED))
    engaged = _until_clock(clock, 0.0, "engaged")
    if on_start == "hold":
        sitl.wait_for(lambda: "stored mission held after a restart" in sitl.daemon_text(),
                      "held", proc=sitl.daemon)
        _until_clock(clock, engaged + 6.0, "six seconds held")
    else:
        sitl.wait_for(lambda: "reason='mission complete'" in sitl.daemon_text(),
                      "the mission finished", proc=sitl.daemon, timeout_s=90.0)
    assert sitl.stop_daemon()[0] == 0
    _terminate(sitl.sim)
    truth = read_truth(sitl.truth_path)
    runlogs = read_runlogs(sitl.state_dir)
    assert len(runlogs) == 2
    row = faultmatrix.measure(f"daemon restarted, GUIDED + armed (on_start: {on_start})", "udp",
                              truth, runlogs, stopped, engaged,
                              note="fault: the first daemon's SIGTERM; recovery: the "
                                   "operator's GUIDED to first motion")
    # No motion from the restart until the operator engages.
    at_rest = stopped + 2.0  # the first daemon's zeros have stopped it by then
    assert all(r.v_cmd == 0.0 and abs(r.v) < faultmatrix.AT_REST_MPS
               for r in truth if at_rest <= r.t <= engaged)
    assert row.over_limit == 0
    assert row.non_finite == 0
    after = [r for r in truth if r.t >= engaged]
    if on_start == "hold":
        assert row.recovery_s is None
        assert all(r.v_cmd == 0.0 for r in after), "a held mission was driven"
        return
    assert row.recovery_s is not None
    assert closest_approach_m(after, *LEGS[-1]) < 0.3, "the mission was not finished"
    # resume goes on down the leg the rover stands on; restart goes back to the first
    # waypoint (within the corner's cut: 0.7 m radius, 125 deg, 0.8 m from the point).
    to_first = closest_approach_m(after, *LEGS[0])
    if on_start == "restart":
        assert to_first < 1.2, to_first
    else:
        assert to_first > 3.0, to_first


# --- frozen pose ------------------------------------------------------------------------


def test_a_frozen_pose_stops_the_rover_and_tracking_resumes_when_it_thaws(sitl: Sitl) -> None:
    freeze_s = 2.0
    sitl.start_daemon("--auto-engage")
    sitl.upload_mission([END])
    sitl.start_sim(duration_s=600.0, faults=(
        f"faults:\n  - {{fault: pose_freeze, at_s: {FAULT_AT_S}, duration_s: {freeze_s}}}\n"))
    truth = _finish_mission(sitl)
    row = faultmatrix.measure("frozen pose 2 s (same time_boot_ms)", "udp", truth,
                              read_runlogs(sitl.state_dir), FAULT_AT_S, FAULT_AT_S + freeze_s)
    v0 = row.speed_at_fault_mps
    assert v0 > 0.4
    # Stopped as for a lost pose: the timeout, then the ramp at the limits.
    budget_s = DEFAULTS.safety.pose_timeout_s + v0 / DEFAULTS.limits.max_accel_mps2 + 0.15 + 0.4
    assert row.stop_time_s is not None, "the rover drove on under a frozen pose"
    assert row.stop_time_s <= budget_s, row
    assert row.stop_distance_m is not None
    assert row.stop_distance_m <= v0 * budget_s
    assert row.recovery_s is not None
    assert row.recovery_s <= RESUME_WITHIN_S, row
    assert closest_approach_m(truth, *END) < 0.3
    assert row.over_limit == 0
    assert row.non_finite == 0
    assert "pose jumped" not in sitl.daemon_text(), "the thawed pose was taken for a jump"


# --- SIGKILL during a mission save --------------------------------------------------------


def _download(gcs_port: int) -> tuple[int, ...]:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255,
                                      source_component=190)
    try:
        transfer = DownloadTransfer(send=conn.mav.send, clock=time.monotonic)
        outcome = run_transfer(conn, transfer)
    finally:
        conn.close()
    assert outcome.ok, outcome.reason
    return tuple(round(item.x, 3) for item in outcome.items)


def test_a_daemon_killed_during_a_mission_save_restarts_clean_with_the_old_or_new_mission(
        sitl: Sitl) -> None:
    old = [(2.0, float(n)) for n in range(3)]
    sitl.store_mission(old)
    sitl.start_daemon()
    sitl.wait_for(lambda: "event=ready" in sitl.daemon_text(), "ready", proc=sitl.daemon)
    store = MissionStore(sitl.state_dir / "mission.json")
    # Long writes (1500 items); on a loaded machine the poll may miss one, then the next
    # upload is tried, and the mission before it is the old one.
    for attempt in range(4):
        new = [(1.0 + 0.01 * n, 5.0 + 0.5 * n + attempt) for n in range(1500)]
        if _kill_during_save(sitl, store, new):
            break
        old = new
    else:
        pytest.fail("no upload's save was caught in flight in 4 tries")
    sitl.daemon_log.rename(sitl.tmp / "daemon-killed.log")
    began = time.monotonic()
    sitl.start_daemon()
    sitl.wait_for(lambda: "event=ready" in sitl.daemon_text(), "restart", proc=sitl.daemon)
    restart_s = time.monotonic() - began
    served = _download(sitl.gcs_port)
    assert served in (tuple(n for _, n in old), tuple(n for _, n in new)), served[:5]
    assert sitl.stop_daemon()[0] == 0
    runlogs = read_runlogs(sitl.state_dir)
    faultmatrix.record(faultmatrix.FaultRow(
        "SIGKILL during a mission save", "udp", 0.0, None, 0.0, None, None, None,
        faultmatrix.over_limits([], runlogs), faultmatrix.non_finite([], runlogs),
        note=f"restarted clean in {restart_s:.1f} s real, serving the "
             f"{'new' if len(served) == len(new) else 'old'} mission ({len(served)} items)"))
    assert faultmatrix.over_limits([], runlogs) == 0


def _kill_during_save(sitl: Sitl, store: MissionStore, new: list[tuple[float, float]]) -> bool:
    """Upload ``new`` and SIGKILL the daemon while the store's temp file exists."""
    import threading

    from pymavlink import mavutil

    assert sitl.daemon is not None
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sitl.gcs_port}",
                                      source_system=255, source_component=190)
    try:
        upload = UploadTransfer(local_items(new), send=conn.mav.send, clock=time.monotonic)
        worker = threading.Thread(target=run_transfer, args=(conn, upload), daemon=True)
        worker.start()
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and worker.is_alive():
            if store.temp_path.exists():
                os.kill(sitl.daemon.pid, signal.SIGKILL)
                sitl.daemon.wait(timeout=10.0)
                break
            time.sleep(0.0005)
        worker.join(timeout=30.0)
    finally:
        conn.close()
    return sitl.daemon.returncode == -signal.SIGKILL

