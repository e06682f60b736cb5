"""`neurotrack sim` as a real process: starts, streams, stops cleanly with a complete log."""

from __future__ import annotations

import asyncio
import contextlib
import csv
import itertools
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import can
import pytest
from neurotrack.sim.runner import CanOptions, SimOptions, Simulator
from pymavlink import mavutil

from neurotrack.link.canframe import DEFAULT_DBC_PATH
from neurotrack.link.clock import ScaledClock
from neurotrack.link.e2e import frame_crc

mavlink: Any = mavutil.mavlink


def _sim(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "neurotrack", "sim", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _companion() -> Any:
    return mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=191)


def _recv(conn: Any, kind: str, timeout_s: float) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.05)
        if msg is not None:
            return msg
    return None


def _command(conn: Any, command: int, *params: float) -> Any:
    p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
    conn.mav.command_long_send(1, 1, command, 0, *p)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        ack = _recv(conn, "COMMAND_ACK", 0.5)
        if ack is not None and ack.command == command:
            return ack
    raise AssertionError(f"no COMMAND_ACK for {command}")


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        return header, list(reader)


def _stop(proc: subprocess.Popen[str], sig: int) -> tuple[int, str]:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=20.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_sim_starts_streams_drives_and_exits_0_on_a_signal_with_a_complete_log(
    tmp_path: Path, sig: int
) -> None:
    log = tmp_path / "truth.csv"
    conn = _companion()
    port = conn.port.getsockname()[1]
    proc = _sim("--mavlink", f"udpout:127.0.0.1:{port}", "--speedup", "5", "--log", str(log),
                "--start", "1,2,0")
    try:
        hb = _recv(conn, "HEARTBEAT", 20.0)
        assert hb is not None, "no HEARTBEAT from the simulator process"
        assert hb.type == mavlink.MAV_TYPE_GROUND_ROVER
        assert _recv(conn, "LOCAL_POSITION_NED", 5.0) is not None
        assert _command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, 15).result == 0
        assert _command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        for _ in range(40):  # 2 s sim at 20 Hz (real 0.4 s)
            conn.mav.set_position_target_local_ned_send(
                0, 1, 1, 8, 1511, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.01)
        code, err = _stop(proc, sig)
    finally:
        conn.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert code == 0, err
    assert "stopped at t=" in err
    header, rows = _rows(log)
    assert header == ["t", "x", "y", "theta", "v", "w", "v_cmd", "w_cmd", "mode", "armed"]
    assert log.read_text().endswith("\n")
    steps = int(err.split(" after ")[1].split()[0])
    assert len(rows) == steps  # every physics step is in the log, none half-written
    ts = [float(r[0]) for r in rows]
    assert ts[0] == 0.0
    assert all(abs((b - a) - 0.005) < 1e-9 for a, b in itertools.pairwise(ts))
    assert float(rows[-1][1]) > 1.5  # it drove east under our setpoints
    assert {r[8] for r in rows} >= {"MANUAL", "GUIDED"}


def test_duration_ends_the_run_by_itself_with_one_row_per_step(tmp_path: Path) -> None:
    log = tmp_path / "truth.csv"
    proc = _sim("--mavlink", "udpout:127.0.0.1:9", "--speedup", "20", "--duration", "2",
                "--physics-hz", "100", "--log", str(log), "--start=-1,2,0.5", "--home=-35,149")
    _, err = proc.communicate(timeout=60.0)
    assert proc.returncode == 0, err
    _, rows = _rows(log)
    assert len(rows) == 200
    assert float(rows[-1][0]) == pytest.approx(1.99)
    assert [float(v) for v in rows[0][1:4]] == [-1.0, 2.0, 0.5]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--speedup", "-1"], "--speedup"),
        (["--start", "1,2"], "--start"),
        (["--home", "95,0"], "latitude"),
        (["--loss", "1.5"], "--loss"),
        (["--boot-mode", "TURBO"], "unknown mode"),
        (["--can-interface", "virtual"], "--can-channel"),
        (["--mavlink", "udpout:192.0.2.1:14550", "--speedup", "5"], "loopback"),
        (["--frobnicate"], "unrecognized"),
        (["--mavlink", "udpout:127.0.0.1"], "expected udpout:HOST:PORT"),
        (["--mavlink", "http://x"], "unknown scheme"),
        (["--sysid", "0"], "sysid"),
        (["--max-speed", "0"], "--max-speed"),
    ],
)
def test_bad_flags_exit_2_with_a_clear_message(args: list[str], needle: str) -> None:
    proc = _sim(*args)
    _, err = proc.communicate(timeout=60.0)
    assert proc.returncode == 2
    assert needle in err


def test_a_bad_fault_file_exits_2_naming_the_fault(tmp_path: Path) -> None:
    faults = tmp_path / "f.yaml"
    faults.write_text("faults:\n  - {fault: gremlins, at_s: 1}\n")
    proc = _sim("--faults", str(faults))
    _, err = proc.communicate(timeout=60.0)
    assert proc.returncode == 2
    assert "gremlins" in err
    assert "faults[0]" in err


async def test_a_can_only_simulator_publishes_poses_and_obeys_velocity_commands(
    tmp_path: Path,
) -> None:
    channel = f"nt-sim-{uuid.uuid4().hex[:12]}"
    options = SimOptions(vehicle=None, can=CanOptions("virtual", channel, DEFAULT_DBC_PATH),
                         speedup=5.0, log_path=tmp_path / "truth.csv")
    sim = Simulator(options, ScaledClock(5.0))
    stop = asyncio.Event()
    task = asyncio.create_task(sim.run(stop))
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        ids: set[int] = set()
        deadline = time.monotonic() + 10.0
        while len(ids) < 2 and time.monotonic() < deadline:
            msg = bus.recv(timeout=0)
            if msg is None:
                await asyncio.sleep(0.005)
            else:
                ids.add(msg.arbitration_id)
        assert ids == {0x110, 0x111}  # POSE_XY and POSE_THETA
        for counter in range(40):  # VEL_CMD v = 0.5 m/s, enabled, at ~100 Hz sim
            data = bytearray(8)
            data[0:2] = (500).to_bytes(2, "little", signed=True)
            data[4] = 1
            data[6] = counter % 16
            data[7] = frame_crc(0x120, bytes(data))
            bus.send(can.Message(arbitration_id=0x120, is_extended_id=False, data=bytes(data)))
            await asyncio.sleep(0.002)
        assert sim.plant.armed  # a bare CAN rover has no arming step
        assert sim.plant.state.x > 0.05
    finally:
        stop.set()
        await asyncio.wait_for(task, 10.0)
        bus.shutdown()
    _, rows = _rows(tmp_path / "truth.csv")
    assert len(rows) == sim.plant.step_count
    assert max(float(r[6]) for r in rows) == pytest.approx(0.5)


def _arm_twice(*flags: str) -> str:
    """Run the simulator, be refused arming twice (1 s apart), stop it; its stderr."""
    conn = _companion()
    port = conn.port.getsockname()[1]
    proc = _sim("--mavlink", f"udpout:127.0.0.1:{port}", "--arm-delay", "100", *flags)
    try:
        assert _recv(conn, "HEARTBEAT", 20.0) is not None
        for _ in range(2):
            ack = _command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == mavlink.MAV_RESULT_FAILED
            time.sleep(1.0)
        code, err = _stop(proc, signal.SIGTERM)
    finally:
        conn.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert code == 0, err
    return err


def test_the_statustexts_the_vehicle_sends_are_printed_by_default_repeats_counted() -> None:
    err = _arm_twice()
    assert err.count("STATUSTEXT (critical) Arm: AHRS: not using configured AHRS type") == 1
    assert "mode MANUAL, disarmed" in err


def test_verbose_prints_every_statustext_repeats_included() -> None:
    err = _arm_twice("-v")
    assert err.count("STATUSTEXT (critical) Arm: AHRS: not using configured AHRS type") == 2
    assert "mode MANUAL, disarmed" in err

def _last_row_t(path: Path) -> float:
    _, rows = _rows(path)
    return float(rows[-1][0])


def test_an_open_ended_fault_run_ends_by_itself_at_its_duration_under_setpoint_traffic(
    tmp_path: Path,
) -> None:
    # A lasting GPS glitch (no duration_s) and a companion flooding the vehicle with
    # setpoints right through the end: the run still ends at --duration by itself,
    # and no physics step at or after the duration reaches the log.
    duration_s, speedup = 3.0, 10.0
    faults = tmp_path / "faults.yaml"
    faults.write_text("faults:\n  - {fault: pose_jump, at_s: 1.0, dx_m: 3.0, dy_m: 0.0}\n")
    log = tmp_path / "truth.csv"
    conn = _companion()
    port = conn.port.getsockname()[1]
    proc = _sim("--mavlink", f"udpout:127.0.0.1:{port}", "--speedup", f"{speedup:g}",
                "--duration", f"{duration_s:g}", "--faults", str(faults), "--log", str(log))
    try:
        assert _recv(conn, "HEARTBEAT", 20.0) is not None, "no HEARTBEAT from the simulator"
        began = time.monotonic()
        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                   1, 0, 0, 0, 0, 0, 0)
        deadline = began + 30.0
        for _ in range(100_000):  # ~1 kHz real until it exits, bounded by count and deadline
            if proc.poll() is not None or time.monotonic() > deadline:
                break
            with contextlib.suppress(OSError):  # the simulator's socket is gone at the end
                conn.mav.set_position_target_local_ned_send(
                    0, 1, 1, 8, 1511, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.001)
        ended_s = time.monotonic() - began
        _, err = proc.communicate(timeout=20.0)
    finally:
        conn.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    # D / speedup = 0.3 real seconds; 10 s covers a loaded machine, not a run that goes on.
    assert ended_s < duration_s / speedup + 10.0, f"ran {ended_s:.1f} s real\n{err}"
    stopped_s = float(err.split("stopped at t=")[1].split()[0])
    assert stopped_s == pytest.approx(duration_s)
    assert _last_row_t(log) <= duration_s
    _, rows = _rows(log)
    assert "GUIDED" in {r[8] for r in rows}, "the setpoint traffic never reached the vehicle"
