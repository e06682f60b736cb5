"""sd_notify over a real $NOTIFY_SOCKET (AF_UNIX datagrams): READY, STATUS, WATCHDOG only
from completed ticks. (Reading the environment is pure: tests/unit/test_notify.py.)"""

from __future__ import annotations

import asyncio
import os
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.daemon import Daemon
from neurotrack.service.notify import Notifier

from neurotrack.link.clock import ScaledClock


def _receiver(address: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(5.0)
    return sock


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    address = str(tmp_path / "notify.sock")
    sock = _receiver(address)
    yield address, sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"neurotrack-test-{uuid.uuid4().hex}"
    sock = _receiver("\0" + name)
    yield "@" + name, sock
    sock.close()


def _drain(sock: socket.socket) -> list[str]:
    sock.setblocking(False)
    out = []
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except BlockingIOError:
        return out
    finally:
        sock.settimeout(5.0)


def test_ready_and_status_reach_a_path_socket(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    notifier = Notifier({"NOTIFY_SOCKET": address})
    assert notifier.ready("state=idle rate_hz=50")
    assert sock.recv(4096).decode() == "READY=1\nSTATUS=state=idle rate_hz=50"
    assert notifier.status("state=tracking")
    assert sock.recv(4096).decode() == "STATUS=state=tracking"
    notifier.close()


def test_an_at_sign_names_the_abstract_namespace(
        abstract_socket: tuple[str, socket.socket]) -> None:
    name, sock = abstract_socket
    notifier = Notifier({"NOTIFY_SOCKET": name})
    assert notifier.stopping()
    assert sock.recv(4096).decode() == "STOPPING=1"
    notifier.close()


def test_watchdog_pings_at_half_the_interval_only(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    notifier = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "2000000",
                         "WATCHDOG_PID": str(os.getpid())})
    assert notifier.watchdog_interval_s == 2.0
    sent = [notifier.tick_completed(t / 100) for t in range(0, 301)]  # ticks over 3 s
    notifier.close()
    assert sum(sent) == 4  # at 0, 1, 2 and 3 s
    assert _drain(sock) == ["WATCHDOG=1"] * 4


def test_a_dead_socket_is_counted_not_fatal(tmp_path: Path) -> None:
    notifier = Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert not notifier.ready("x")
    notifier.close()
    assert notifier.errors == 1


async def _until(condition: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
    """Wait for ``condition`` (generous real-time bound: this is a net, not a claim)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what}: not within {timeout_s} s"
        await asyncio.sleep(0.01)


async def test_the_daemon_says_ready_once_up_and_pings_only_while_ticking(
        path_socket: tuple[str, socket.socket], tmp_path: Path) -> None:
    # Synced on events (READY, 50 completed ticks, the task's end), not on a time window;
    # the rate bounds are stated per tick and per real second of the whole run, so a
    # loaded machine (slow or skipped ticks) cannot make them fail.
    address, sock = path_socket
    config = load_config(None, {"link.url": "memory:notify-test", "link.gcs_url": None,
                                "storage.state_dir": str(tmp_path / "state")})
    notifier = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "100000"})
    half_interval_s = 0.05  # a ping at most every WATCHDOG_USEC / 2
    daemon = Daemon(config, ScaledClock(), notifier=notifier)
    messages: list[str] = []
    sock.setblocking(False)
    loop = asyncio.get_running_loop()
    loop.add_reader(sock.fileno(), lambda: messages.append(sock.recv(4096).decode()))
    stop = asyncio.Event()
    began = time.monotonic()
    task = asyncio.create_task(daemon.run(stop))
    try:
        await asyncio.wait_for(daemon.ready.wait(), 30.0)
        await _until(lambda: daemon.stats.ticks >= 50 and messages.count("WATCHDOG=1") >= 4,
                     "50 ticks and 4 watchdog pings")
        stop.set()
        assert await asyncio.wait_for(task, 10.0) == 0
        ran_s = time.monotonic() - began
    finally:
        loop.remove_reader(sock.fileno())
    messages += _drain(sock)  # AF_UNIX datagrams are queued when sendto returns
    assert messages[0].startswith("READY=1\nSTATUS=state=waiting")
    assert messages[-1] == "STOPPING=1"
    assert "WATCHDOG=1" not in messages[messages.index("STOPPING=1"):], "a ping after stopping"
    pings, ticks = messages.count("WATCHDOG=1"), daemon.stats.ticks
    assert pings <= ticks, "only completed ticks ping"
    assert pings <= 1 + ran_s / half_interval_s, "pings more often than half the interval"
    # At most 5 ticks fall in one half interval (late ticks are skipped, never bunched),
    # so rare pings (every 10th tick, once a second) fail this whatever the load.
    assert pings >= ticks / 5 - 1, (pings, ticks)
