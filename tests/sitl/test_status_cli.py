"""``neurotrack status`` against a telemetry publisher and against a real daemon."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import signal
import socket
import sys
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.telemetry import StatusSnapshot, Telemetry

pytestmark = pytest.mark.sitl

SNAPSHOT = StatusSnapshot(
    state="tracking", cross_track_m=0.25, pos_error_m=0.5, rate_hz=49.5, missed_ticks=2,
    rejected_poses=3, waypoint_index=4, pose_age_s=0.02, progress=0.4, engaged=True,
    reason=None, mode=15, armed=True, vehicle_age_s=0.4, x_m=1.5, y_m=2.5, speed_mps=0.5,
    command_speed_mps=0.55,
)


async def status(*args: str, timeout_s: float = 60.0) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "neurotrack", "status", *args,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )
    out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()


@dataclasses.dataclass
class Publisher:
    link: MavlinkLink
    telemetry: Telemetry
    snapshot: StatusSnapshot = SNAPSHOT
    ticks: int = 0


KEY = bytes(range(32))


@pytest.fixture(params=[None], ids=["unsigned"])
async def publisher(request: pytest.FixtureRequest) -> AsyncIterator[Publisher]:
    """A daemon stand-in: a udpin link on (1, 191) publishing a snapshot at 20 Hz."""
    link = MavlinkLink("udpin:127.0.0.1:0", name="gcs", signing_key=request.param)
    await link.open()
    pub = Publisher(link, Telemetry([link], rate_hz=4.0))

    link.add_handler(pub.telemetry.handle)  # answers the request for the state text

    async def run() -> None:
        loop = asyncio.get_running_loop()
        while True:
            pub.ticks += 1
            snap = dataclasses.replace(pub.snapshot, missed_ticks=pub.ticks)
            pub.telemetry.publish(snap, loop.time())
            await asyncio.sleep(0.05)

    task = asyncio.create_task(run())
    yield pub
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
    await link.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


async def test_status_prints_what_the_daemon_publishes_as_json(publisher: Publisher) -> None:
    rc, out, err = await status("--to", f"udpout:127.0.0.1:{publisher.link.local_port}",
                                "--json", "--timeout-s", "20")
    assert rc == 0, err
    got = json.loads(out)
    assert got["state"] == "tracking"
    assert got["engaged"] is True
    assert (got["mode"], got["armed"]) == ("GUIDED", True)
    assert (got["x_m"], got["y_m"]) == (pytest.approx(1.5), pytest.approx(2.5))
    assert got["speed_mps"] == pytest.approx(0.5)
    assert got["cross_track_m"] == pytest.approx(0.25)
    assert got["pos_error_m"] == pytest.approx(0.5)
    assert got["rate_hz"] == pytest.approx(49.5)
    assert (got["rejected_poses"], got["current_item"]) == (3, 4)
    assert got["progress"] == pytest.approx(0.4)
    assert got["missed_ticks"] >= 1
    assert got["link"]["messages"] > 0


async def test_status_started_after_a_change_still_shows_the_reason(
        publisher: Publisher) -> None:
    publisher.snapshot = dataclasses.replace(SNAPSHOT, state="idle", engaged=False,
                                             armed=False, reason="vehicle disarmed")
    await asyncio.sleep(0.2)  # the state text has gone out, to nobody
    rc, out, err = await status("--to", f"udpout:127.0.0.1:{publisher.link.local_port}",
                                "--timeout-s", "20")
    assert rc == 0, err
    rows = dict(line.strip().split(None, 1) for line in out.splitlines()[1:3])
    assert rows["state"] == "idle (vehicle disarmed)"
    assert rows["vehicle"].startswith("GUIDED, disarmed")


async def test_status_shows_a_readable_table(publisher: Publisher) -> None:
    publisher.snapshot = dataclasses.replace(SNAPSHOT, cross_track_m=None)
    rc, out, err = await status("--to", f"udpout:127.0.0.1:{publisher.link.local_port}",
                                "--timeout-s", "20")
    assert rc == 0, err
    rows = {line[2:15].strip(): line[16:] for line in out.splitlines()[1:]}
    assert rows["state"] == "tracking"
    assert rows["vehicle"].startswith("GUIDED, armed, engaged (heard ")
    assert rows["position"] == "x 1.50 m east, y 2.50 m north"
    assert rows["speed"] == "0.50 m/s (command 0.55 m/s)"
    assert rows["current item"] == "4 (progress 40%)"
    assert rows["errors"].startswith("cross-track - m")  # unknown, shown as a dash
    assert rows["link"].startswith("heard ")


async def test_status_watch_says_stale_when_the_daemon_falls_silent(
        publisher: Publisher) -> None:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "neurotrack", "status", "--to",
        f"udpout:127.0.0.1:{publisher.link.local_port}", "--watch", "--json",
        "--timeout-s", "20", stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    assert proc.stdout is not None
    try:
        first = json.loads(await asyncio.wait_for(proc.stdout.readline(), 30.0))
        assert first["stale"] is False
        await publisher.link.close()  # the daemon is gone
        for _ in range(30):  # bounded: one line a second at most
            line = json.loads(await asyncio.wait_for(proc.stdout.readline(), 30.0))
            if line["stale"]:
                break
        assert line["stale"] is True
        assert line["state"] is None
        assert line["current_item"] is None
        assert line["progress"] is None
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = await asyncio.wait_for(proc.communicate(), 30.0)
    assert proc.returncode == 0, err.decode()
    assert b"Traceback" not in err


async def test_status_watch_refreshes_with_new_values(publisher: Publisher) -> None:
    rc, out, err = await status("--to", f"udpout:127.0.0.1:{publisher.link.local_port}",
                                "--json", "--watch", "--count", "3", "--timeout-s", "20")
    assert rc == 0, err
    updates = [json.loads(line) for line in out.splitlines()]
    assert len(updates) == 3
    missed = [u["missed_ticks"] for u in updates]
    assert missed == sorted(missed)
    assert missed[0] < missed[-1]


async def test_status_exits_1_with_a_message_when_nothing_is_heard() -> None:
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    rc, out, err = await status("--to", url, "--timeout-s", "1")
    assert rc == 1
    assert out == ""
    assert (f"no answer from 1/191 at {url} within 1 s: is the daemon running and is its "
            "ground-station endpoint this one?") in err


async def test_status_ignores_values_from_other_components(publisher: Publisher) -> None:
    # The publisher is 1/191; asking for 1/192 must hear nothing.
    rc, _, err = await status("--to", f"udpout:127.0.0.1:{publisher.link.local_port}",
                              "--target", "1/192", "--timeout-s", "1.5")
    assert rc == 1
    assert "no answer from 1/192" in err


async def test_status_reads_a_real_daemon(tmp_path: Path) -> None:
    port = free_udp_port()
    daemon = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "neurotrack", "run", "--link", "memory:status-test",
        "--gcs", f"udpin:127.0.0.1:{port}", "--state-dir", str(tmp_path),
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )
    try:
        rc, out, err = await status("--to", f"udpout:127.0.0.1:{port}", "--json",
                                    "--timeout-s", "30")
        assert rc == 0, err
        got = json.loads(out)
        assert got["state"] == "waiting"  # a memory link nobody drives: no vehicle, no motion
        assert got["reason"] == "waiting for vehicle status on memory:status-test"
        assert got["engaged"] is False
        assert got["vehicle_stale"] is True
        assert got["rate_hz"] > 10.0
    finally:
        daemon.send_signal(signal.SIGTERM)
        _, daemon_err = await asyncio.wait_for(daemon.communicate(), 30.0)
    assert daemon.returncode == 0, daemon_err.decode()[-2000:]


@pytest.mark.parametrize("publisher", [KEY], ids=["signed"], indirect=True)
async def test_status_needs_the_key_of_a_signing_daemon(
    publisher: Publisher, tmp_path: Path
) -> None:
    url = f"udpout:127.0.0.1:{publisher.link.local_port}"
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex() + "\n")
    rc, out, err = await status("--to", url, "--json", "--timeout-s", "20",
                                "--signing-key", str(key_file))
    assert rc == 0, err
    assert json.loads(out)["state"] == "tracking"
    rc, _, err = await status("--to", url, "--timeout-s", "1.5")
    assert rc == 1  # unsigned heartbeats are refused, so the daemon never answers us
    assert "no answer from 1/191" in err
    assert publisher.link.counters["rejected_unsigned"] >= 1


async def test_status_refuses_a_malformed_key_file(tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text("abc")
    rc, _, err = await status("--to", "udpout:127.0.0.1:9", "--signing-key", str(key_file))
    assert rc == 2
    assert f"{key_file}: holds 3 hex digits; a signing key is 64 hex digits" in err
