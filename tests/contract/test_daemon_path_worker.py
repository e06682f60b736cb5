"""The daemon with its path worker process: a worker killed mid-build is a failed build.

The whole daemon in process on the memory transport (the harness of
test_daemon_memory.py) with a real worker process. The worker here is our own
PathWorker whose first path build kills it (``os._exit`` in the worker: what the
kernel's OOM killer or a crash would do), nothing of the library replaced.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

from neurotrack.service.control.safety import State
from neurotrack.service.worker import PathWorker

from tests.contract.test_daemon_memory import _config, _mission, _run, _store_mission, running

T = TypeVar("T")
SQUARE = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]


class KillingWorker(PathWorker):
    """A path worker whose first ``kills`` path builds end its process."""

    def __init__(self, kills: int) -> None:
        super().__init__()
        self.kills = kills
        self.builds = 0

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        if getattr(fn, "__name__", "") == "build_tables":
            self.builds += 1
            if self.kills > 0:
                self.kills -= 1
                return super().submit(os._exit, 9)
        return super().submit(fn, *args, **kwargs)


def test_a_path_build_that_kills_its_worker_leaves_the_mission_kept_and_the_daemon_running(
        tmp_path: Path) -> None:
    name = "test-worker-killed"
    config = _config(tmp_path, name)
    _store_mission(config, SQUARE)
    worker = KillingWorker(kills=1)

    async def main() -> None:
        async with running(config, name, path_worker=worker) as h:
            daemon = h.daemon
            await h.wait_for(lambda: "path build failed" in (daemon.control.reason or ""), None)
            assert "BrokenProcessPool" in (daemon.control.reason or "")
            assert daemon.control.state is not State.TRACKING
            assert daemon.missions is not None
            assert daemon.missions.current is not None
            assert not daemon.missions.current.is_empty  # kept, as an undrivable one is
            ticks = daemon.stats.ticks
            await h.wait_for(lambda: daemon.stats.ticks > ticks + 25, 5.0)  # still ticking
            assert h.rover.vehicle.last_command is not None
            assert (h.rover.vehicle.last_command.v, h.rover.vehicle.last_command.w) == (0.0, 0.0)
            # The next build gets a new worker: the same mission, sent again, is driven.
            daemon._on_mission(_mission(SQUARE))
            await h.wait_for(lambda: daemon.control.state is State.TRACKING, None)
            assert worker.builds == 2
            assert worker.starts == 2

    _run(main)
