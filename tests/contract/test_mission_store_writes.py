"""Mission store writes run off the caller's thread, are coalesced, and precede the ACK.

The server gets a real one-thread pool for its writes, as the daemon gives it, and
a store whose writes are slow (the fault hook waits 100 ms before the rename, a busy
SD card); the GCS side is the unit tier's packed-and-parsed fake link.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.mission.model import Mission
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.unit.test_mission_server import Client, FakeLink, acks

pytestmark = pytest.mark.contract
WRITE_S = 0.1  # each write waits this long before its rename (a slow card)


class SlowStore:
    """A real MissionStore whose writes take WRITE_S and record the thread they ran on."""

    def __init__(self, path: Path) -> None:
        self.threads: list[str] = []
        self.store = MissionStore(path, before_rename=self._slow)

    def _slow(self, _tmp: Path) -> None:
        self.threads.append(threading.current_thread().name)
        time.sleep(WRITE_S)


def _upload(server: MissionServer, link: FakeLink, gcs: Client, north_m: float) -> float:
    """Feed one 1-item upload; returns the longest handle() call [s]."""
    longest = 0.0
    for msg in (gcs.count(1), gcs.item_int(0, round(north_m * 1e4), 0)):
        began = time.perf_counter()
        server.handle(msg, link)
        longest = max(longest, time.perf_counter() - began)
    return longest


def _poll_until(server: MissionServer, done: Any, timeout_s: float = 20.0) -> float:
    """Poll as the daemon does (20 Hz here faster) until ``done()``; the longest poll [s]."""
    longest, deadline = 0.0, time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, "the writes did not finish"
        began = time.perf_counter()
        server.poll(time.monotonic())
        longest = max(longest, time.perf_counter() - began)
        time.sleep(0.01)
    return longest


def test_writes_run_off_the_caller_and_the_ack_follows_the_write(tmp_path: Path) -> None:
    slow = SlowStore(tmp_path / "mission.json")
    missions: list[Mission] = []
    with ThreadPoolExecutor(1, thread_name_prefix="mission-store") as pool:
        server = MissionServer(store=slow.store, origin=lambda: None,
                               on_mission=missions.append, clock=time.monotonic,
                               save_executor=pool)
        link, gcs = FakeLink(), Client()
        longest = _upload(server, link, gcs, 3.0)
        assert acks(link) == []  # not before the mission is on disk
        longest = max(longest, _poll_until(server, lambda: bool(acks(link))))
    assert acks(link) == [mav.MAV_MISSION_ACCEPTED]
    assert slow.store.load() == server.current == missions[-1]
    assert slow.threads == ["mission-store_0"]
    assert longest < WRITE_S / 2, f"a call on the caller's thread took {longest * 1e3:.1f} ms"


def test_a_burst_of_uploads_costs_fewer_writes_and_every_uploader_is_answered(
        tmp_path: Path) -> None:
    slow = SlowStore(tmp_path / "mission.json")
    missions: list[Mission] = []
    with ThreadPoolExecutor(1, thread_name_prefix="mission-store") as pool:
        server = MissionServer(store=slow.store, origin=lambda: None,
                               on_mission=missions.append, clock=time.monotonic,
                               save_executor=pool)
        link, gcs = FakeLink(), Client()
        for n in range(6):  # six uploads in a row, each while the last is being written
            _upload(server, link, gcs, float(n + 1))
        _poll_until(server, lambda: server.saves_pending == 0)
    assert acks(link) == [mav.MAV_MISSION_ACCEPTED] * 6
    assert len(slow.threads) <= 3, f"{len(slow.threads)} writes for 6 uploads"
    stored = slow.store.load()
    assert stored is not None
    assert stored == server.current
    assert stored.waypoints_enu == ((0.0, 6.0),)  # the last one won
    assert missions[-1] == stored
    assert len(missions) < 6  # superseded ones are not handed on
