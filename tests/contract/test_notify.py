"""sd_notify over a real $NOTIFY_SOCKET (AF_UNIX datagrams): READY, STATUS, WATCHDOG only
from completed ticks. (Reading the environment is pure: tests/unit/test_notify.py.)"""

from __future__ import annotations

import asyncio
import os
import socket
import uuid
from collections.abc import Iterator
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


async def test_the_daemon_says_ready_once_up_and_pings_only_while_ticking(
        path_socket: tuple[str, socket.socket], tmp_path: Path) -> None:
    address, sock = path_socket
    config = load_config(None, {"link.url": "memory:notify-test", "link.gcs_url": None,
                                "storage.state_dir": str(tmp_path / "state")})
    notifier = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "100000"})
    daemon = Daemon(config, ScaledClock(), notifier=notifier)
    messages: list[str] = []
    sock.setblocking(False)
    loop = asyncio.get_running_loop()
    loop.add_reader(sock.fileno(), lambda: messages.append(sock.recv(4096).decode()))
    stop = asyncio.Event()
    task = asyncio.create_task(daemon.run(stop))
    try:
        await asyncio.wait_for(daemon.ready.wait(), 10.0)
        await asyncio.sleep(0.5)
        stop.set()
        assert await asyncio.wait_for(task, 5.0) == 0
        await asyncio.sleep(0.05)
    finally:
        loop.remove_reader(sock.fileno())
    messages += _drain(sock)
    assert messages[0].startswith("READY=1\nSTATUS=state=idle")
    pings = messages.count("WATCHDOG=1")
    assert 4 <= pings <= 12  # every 50 ms of a 0.5 s run, ticks completing at 50 Hz
    assert messages[-1] == "STOPPING=1"
    assert daemon.stats.ticks >= 15
