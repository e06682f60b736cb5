"""Mission acceptance at upload: a mission whose path cannot be built, or is over the
path-build budget, is refused with a MISSION_ACK error and a STATUSTEXT saying why,
and is not stored; the check runs off the event loop (on an executor)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor, Future
from functools import partial
from pathlib import Path
from typing import Any

from neurotrack.service.mission.model import Mission
from neurotrack.service.mission.pathcheck import RESULT_INVALID, path_problem
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from pymavlink.dialects.v20 import ardupilotmega as mav

from neurotrack.waypoints import MAX_PATH_NODES, PathLimits
from tests.unit.test_mission_server import Client, FakeLink, acks, texts


class HeldExecutor(Executor):
    """Runs submitted work only when told to (a worker thread that takes its time)."""

    def __init__(self) -> None:
        self.held: list[tuple[Future[Any], Callable[[], Any]]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        self.held.append((future, lambda: fn(*args, **kwargs)))
        return future

    def run_all(self) -> None:
        for future, work in self.held:
            future.set_result(work())
        self.held.clear()


class Rig:
    def __init__(self, tmp_path: Path, limits: PathLimits, executor: Executor | None,
                 check: Callable[[Mission], tuple[int, str] | None] | None = None) -> None:
        self.now = 0.0
        self.store = MissionStore(tmp_path / "mission.json")
        self.link = FakeLink()
        self.missions: list[Mission] = []
        self.server = MissionServer(store=self.store, origin=lambda: None,
                                    on_mission=self.missions.append, clock=lambda: self.now,
                                    check=check or partial(path_problem, limits=limits),
                                    executor=executor)

    def upload(self, client: Client, points_ned_m: list[tuple[float, float]]) -> None:
        self.server.handle(client.count(len(points_ned_m)), self.link)
        for seq, (x, y) in enumerate(points_ned_m):
            self.server.handle(client.item(seq, x, y), self.link)


def square(side_m: float, n: int) -> list[tuple[float, float]]:
    corners = [(0.0, 0.0), (side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    return [(x - side_m / 2, y - side_m / 2) for x, y in (corners[i % 4] for i in range(n))]


def test_a_mission_over_the_path_budget_is_refused_naming_the_limit_and_not_stored(
        tmp_path: Path) -> None:
    rig = Rig(tmp_path, PathLimits(turn_radius_m=100.0), executor=None)
    rig.upload(Client(), [(0.0, 0.0), (20.0, 0.0)])
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    kept = rig.store.load()
    rig.link.take()
    rig.upload(Client(), square(14_000.0, 200))
    assert acks(rig.link) == [mav.MAV_MISSION_NO_SPACE]
    assert "over the limit of" in texts(rig.link)
    assert str(MAX_PATH_NODES - 2000) in texts(rig.link)
    assert rig.store.load() == kept == rig.server.current
    assert len(rig.missions) == 1


def test_a_mission_whose_path_reverses_on_itself_is_refused_as_invalid(tmp_path: Path) -> None:
    rig = Rig(tmp_path, PathLimits(), executor=None)
    rig.upload(Client(), [(0.0, 0.0), (0.0, 10.0), (0.1, 0.0)])  # NED: out and back
    assert acks(rig.link) == [RESULT_INVALID]
    assert "path cannot be built" in texts(rig.link)
    assert "at item 1," in texts(rig.link)  # the seq, as ground stations count
    assert rig.store.load() is None


def test_the_2000_item_mission_on_a_14_km_square_is_accepted(tmp_path: Path) -> None:
    rig = Rig(tmp_path, PathLimits(), executor=None)
    rig.upload(Client(), square(14_000.0, 2000))
    assert acks(rig.link) == [mav.MAV_MISSION_ACCEPTED]
    assert len(rig.missions[-1].waypoints_enu) == 2000


def test_while_a_mission_is_checked_the_ack_waits_and_another_sender_is_denied(
        tmp_path: Path) -> None:
    held = HeldExecutor()
    rig = Rig(tmp_path, PathLimits(), executor=held)
    rig.upload(Client(), [(0.0, 0.0), (20.0, 0.0)])
    assert acks(rig.link) == []
    assert rig.server.upload_in_progress
    rig.server.handle(Client(246, 190).count(2), rig.link)
    assert acks(rig.link) == [mav.MAV_MISSION_DENIED]
    rig.server.poll(0.1)
    assert acks(rig.link) == [mav.MAV_MISSION_DENIED]  # still checking
    held.run_all()
    rig.server.poll(0.2)
    assert acks(rig.link) == [mav.MAV_MISSION_DENIED, mav.MAV_MISSION_ACCEPTED]
    assert rig.store.load() == rig.missions[-1]


def test_a_check_that_raises_refuses_the_upload_instead_of_ending_the_server(
        tmp_path: Path) -> None:
    def broken(mission: Mission) -> tuple[int, str] | None:
        raise MemoryError("Unable to allocate 428. MiB")

    rig = Rig(tmp_path, PathLimits(), executor=None, check=broken)
    rig.upload(Client(), [(0.0, 0.0), (20.0, 0.0)])
    assert acks(rig.link) == [mav.MAV_MISSION_ERROR]
    assert "path check failed: MemoryError" in texts(rig.link)
    assert rig.store.load() is None
