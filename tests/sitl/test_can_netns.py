"""CAN across two processes: python-can's udp_multicast bus inside a private network namespace.

Without kernel CAN (no vcan here), python-can's ``udp_multicast`` interface is
the cross-process bus. It must never run on the machine's real network, so
this test creates its own uniquely named namespace holding only a loopback
device with a multicast route, runs the simulated rover and a daemon-side
receiver in it (``ip netns exec``) as two processes, and deletes it in a
``finally``. Where ``ip netns add`` is not permitted the test is skipped.

The multicast group and port are the namespace's own: nothing else can bind
inside a namespace created for this test alone.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.config import load_config

from .conftest import closest_approach_m, read_runlog, read_truth

pytestmark = [pytest.mark.sitl, pytest.mark.slow]

GROUP = "239.74.163.2"

ROVER_SCRIPT = """
import asyncio, json, sys
from neurotrack.geometry import Pose
from neurotrack.sim.can_rover import CanRover, open_can_bus
from neurotrack.link.clock import ScaledClock
from neurotrack.sim.faults import Fault, FaultSchedule
from neurotrack.sim.plant import Plant, PlantConfig

async def main(max_s):
    plant = Plant(PlantConfig(start=Pose(1.0, -2.0, 0.0)), armed=True)
    bus = open_can_bus("udp_multicast", GROUP)
    clock = ScaledClock()
    rover = CanRover(plant, bus, pose_rate_hz=50.0, cmd_timeout_s=0.5, clock=clock)
    task = asyncio.create_task(rover.run())
    loop = asyncio.get_running_loop()
    end = loop.time() + max_s
    while rover.counters.commands_accepted == 0 and loop.time() < end:
        await asyncio.sleep(0.01)
    # Once the daemon is listening (it commands), corrupt every frame for 0.2 s.
    t0 = clock.now() + 0.5
    plant.faults = FaultSchedule((Fault("corrupt_frames", at_s=t0, duration_s=0.2),))
    accepted, quiet_since = rover.counters.commands_accepted, loop.time()
    while loop.time() < end and loop.time() - quiet_since < 1.5:  # until the daemon is done
        await asyncio.sleep(0.05)
        if rover.counters.commands_accepted != accepted:
            accepted, quiet_since = rover.counters.commands_accepted, loop.time()
    task.cancel()
    try:
        await task
    except asyncio.CancelledError:
        pass
    bus.shutdown()
    c = rover.counters
    s = plant.state
    print(json.dumps({"poses_sent": c.poses_sent, "corrupted": c.frames_corrupted,
                      "accepted": c.commands_accepted, "rejected": c.commands_rejected,
                      "timeouts": c.command_timeouts, "x": s.x, "y": s.y, "v": s.v}))

asyncio.run(main(float(sys.argv[1])))
"""

DAEMON_SCRIPT = """
import asyncio, json, sys
from neurotrack.geometry import Command
from neurotrack.service.transports.base import PoseSample, VehicleStatus
from neurotrack.service.canbus.transport import CanBusSettings, CanTransport

async def main(drive_s):
    transport = CanTransport(CanBusSettings("udp_multicast", GROUP), open_timeout_s=20.0)
    poses, statuses, first, last = 0, 0, None, None
    async with transport:
        loop = asyncio.get_running_loop()
        end = loop.time() + drive_s
        while loop.time() < end:
            try:
                event = await asyncio.wait_for(transport.recv(), 1.0)
            except TimeoutError:
                break
            if isinstance(event, PoseSample):
                poses += 1
                first = first or event.pose
                last = event.pose
                await transport.send(Command(0.5, 0.0))
            elif isinstance(event, VehicleStatus):
                statuses += 1
        for _ in range(5):  # stop the rover before leaving
            await transport.send(Command(0.0, 0.0))
            await asyncio.sleep(0.02)
    c = transport.counters
    print(json.dumps({"poses": poses, "statuses": statuses, "first_x": first.x,
                      "first_y": first.y, "last_x": last.x, "sent": c.commands_sent,
                      "rejected": c.poses_rejected, "extra": c.extra}))

asyncio.run(main(float(sys.argv[1])))
"""


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=False)


@pytest.fixture
def namespace() -> Iterator[str]:
    if shutil.which("ip") is None:
        pytest.skip("the ip tool (iproute2) is not installed")
    name = f"nt-can-{uuid.uuid4().hex[:10]}"
    created = _ip("netns", "add", name)
    if created.returncode != 0:
        pytest.skip(f"cannot create a network namespace here: {created.stderr.strip()}")
    try:
        for step in (("link", "set", "lo", "up"), ("route", "add", "224.0.0.0/4", "dev", "lo")):
            result = _ip("netns", "exec", name, "ip", *step)
            assert result.returncode == 0, f"ip {' '.join(step)} failed: {result.stderr}"
        yield name
    finally:
        _delete_namespace(name)


def _delete_namespace(name: str) -> None:
    """Delete the namespace, retrying briefly (concurrent ip netns calls can be busy)."""
    for _ in range(10):  # bounded: 10 x 0.1 s
        if _ip("netns", "del", name).returncode == 0:
            return
        time.sleep(0.1)
    listed = _ip("netns", "list").stdout
    assert name not in listed, f"could not delete network namespace {name}"


def _spawn(namespace: str, script: str, arg: float) -> subprocess.Popen[str]:
    code = f"GROUP = {GROUP!r}\n{script}"
    return subprocess.Popen(
        ["ip", "netns", "exec", namespace, sys.executable, "-c", code, str(arg)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _result(proc: subprocess.Popen[str], timeout_s: float) -> dict[str, Any]:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, f"process failed ({proc.returncode}):\n{err}"
    lines = out.strip().splitlines()
    assert lines, f"no output; stderr:\n{err}"
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def test_the_namespace_has_only_loopback(namespace: str) -> None:
    listed = _ip("netns", "exec", namespace, "ls", "/sys/class/net")
    assert listed.stdout.split() == ["lo"]


def test_a_rover_process_and_a_daemon_process_drive_over_udp_multicast(namespace: str) -> None:
    rover = _spawn(namespace, ROVER_SCRIPT, 40.0)
    daemon = None
    try:
        daemon = _spawn(namespace, DAEMON_SCRIPT, 2.5)  # drive for 2.5 s once open
        d = _result(daemon, 60.0)
        r = _result(rover, 60.0)
    finally:
        for proc in (rover, daemon):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=10)
    # The daemon heard the rover where it started and saw it drive forward (+x, ENU).
    assert d["first_x"] == pytest.approx(1.0, abs=0.05)
    assert d["first_y"] == pytest.approx(-2.0, abs=0.001)
    assert d["last_x"] > d["first_x"] + 0.5  # 0.5 m/s for ~2 s, minus the start-up lag
    assert d["poses"] >= 50  # 50 Hz for 2.5 s, with margin for a loaded machine
    assert d["statuses"] >= 2  # link-alive status about once a second
    # The corrupt_frames window: each corrupted pose frame was rejected by its CRC.
    assert 16 <= r["corrupted"] <= 24  # 0.2 s at 50 Hz, two frames per pose (+-2 late ticks)
    assert d["extra"]["crc_errors"] == r["corrupted"]
    assert d["rejected"] == r["corrupted"]
    # The rover took every command intact and stopped when the daemon went quiet.
    assert r["accepted"] >= d["poses"] * 0.9
    assert r["rejected"] == 0
    assert r["timeouts"] >= 1
    assert abs(r["v"]) < 0.05


# -- the real daemon and the real simulator, as an operator runs them --------------

ROOT = Path(__file__).resolve().parents[2]
MISSION = [(2.0, 0.0), (2.0, 1.5)]  # ENU metres; real time (no --speedup off loopback)


def _neurotrack(namespace: str, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("NOTIFY_SOCKET", None)
    command = ["ip", "netns", "exec", namespace, sys.executable, "-m", "neurotrack", *argv]
    with log.open("wb") as out:
        return subprocess.Popen(command, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, env=env)


def _wait_text(path: Path, text: str, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in (path.read_text() if path.exists() else ""):
        assert proc.poll() is None, f"exited {proc.returncode}:\n{path.read_text()}"
        assert time.monotonic() < deadline, f"no {text!r} in {timeout_s} s:\n{path.read_text()}"
        time.sleep(0.05)


def test_neurotrack_run_drives_neurotrack_sim_over_udp_multicast(
    namespace: str, tmp_path: Path
) -> None:
    state = tmp_path / "state"
    mission_file = tmp_path / "mission.yaml"
    mission_file.write_text("frame: local\nwaypoints:\n" + "".join(
        f"  - {{x: {x}, y: {y}}}\n" for x, y in MISSION))
    truth_path = tmp_path / "truth.csv"
    url = f"can:udp_multicast:{GROUP}"
    daemon = _neurotrack(
        namespace, ["run", "--link", url, "--state-dir", str(state)], tmp_path / "daemon.log"
    )
    sim = None
    try:
        _wait_text(tmp_path / "daemon.log", "event=ready", daemon, 30.0)
        # A CAN rover has no mode to select: the upload is what engages it.
        upload = _neurotrack(namespace, ["upload", str(mission_file)], tmp_path / "upload.log")
        assert upload.wait(timeout=60.0) == 0, (tmp_path / "upload.log").read_text()
        sim = _neurotrack(
            namespace,
            ["sim", "--mavlink", "none", "--can-interface", "udp_multicast", "--can-channel",
             GROUP, "--duration", "14", "--log", str(truth_path)],
            tmp_path / "sim.log",
        )  # fmt: skip
        assert sim.wait(timeout=60.0) == 0, (tmp_path / "sim.log").read_text()
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=10.0) == 0, (tmp_path / "daemon.log").read_text()
    finally:
        for proc in (daemon, sim):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
    text = (tmp_path / "daemon.log").read_text()
    assert "event=ready" in text
    truth = read_truth(truth_path)
    for wx, wy in MISSION:
        assert closest_approach_m(truth, wx, wy) < 0.5, (wx, wy)
    limits = load_config().limits
    assert max(abs(r.v_cmd) for r in truth) <= limits.max_speed_mps + 0.0005  # + half an LSB
    assert max(abs(r.w_cmd) for r in truth) <= limits.max_yaw_rate_rad_s + 0.0005
    end = truth[-1]
    assert math.hypot(end.x - MISSION[-1][0], end.y - MISSION[-1][1]) < 0.3
    assert abs(end.v) < 0.01
    assert "holding" in {row["state"] for row in read_runlog(state)}
