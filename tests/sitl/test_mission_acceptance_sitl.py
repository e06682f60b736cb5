"""The real daemon refuses, at upload, a mission it could not drive or build within
its path budget: ``neurotrack upload`` exits 1 with the daemon's reason, and the
previous mission stays active and on disk (issue 10, finding 1)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.sitl.test_upload_roundtrip import EXAMPLES, DaemonRig

pytestmark = pytest.mark.sitl


def write_local_waypoints(path: Path, points_ned_m: list[tuple[float, float]]) -> Path:
    lines = ["QGC WPL 110"]
    for seq, (north, east) in enumerate(points_ned_m):
        lines.append(f"{seq}\t0\t1\t16\t0\t0\t0\t0\t{north}\t{east}\t0\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


def square(side_m: float, n: int) -> list[tuple[float, float]]:
    corners = [(0.0, 0.0), (side_m, 0.0), (side_m, side_m), (0.0, side_m)]
    return [(x - side_m / 2, y - side_m / 2) for x, y in (corners[i % 4] for i in range(n))]


@pytest.fixture(scope="module")
def wide_turns(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonRig]:
    # 100 m corners: 200 of them on a 14 km square need ~0.3 M nodes, over the budget.
    daemon = DaemonRig(tmp_path_factory.mktemp("wide"),
                       config="path:\n  turn_radius_m: 100.0\n")
    try:
        daemon.start()
        # Once the origin is known a local mission records it when accepted; before
        # that, the daemon writes it again when the origin comes, which would change
        # the bytes on disk that the tests below hold still.
        daemon.wait_for_origin()
        yield daemon
    finally:
        daemon.stop()


def test_a_mission_over_the_path_budget_is_refused_with_the_daemons_reason(
        wide_turns: DaemonRig) -> None:
    assert wide_turns.cli("upload", str(EXAMPLES / "square_local.csv"))[0] == 0
    on_disk = wide_turns.store.path.read_bytes()
    big = write_local_waypoints(wide_turns.folder / "big.waypoints", square(14_000.0, 200))
    status, _, err = wide_turns.cli("upload", str(big), process=True)
    assert status == 1, err
    assert "MAV_MISSION_NO_SPACE" in err
    assert "over the limit of" in err
    assert wide_turns.store.path.read_bytes() == on_disk
    assert wide_turns.cli("mission", "download")[1].startswith("5 items")  # square_local


def test_a_mission_that_reverses_on_itself_is_refused_naming_the_waypoint(
        wide_turns: DaemonRig) -> None:
    on_disk = wide_turns.store.path.read_bytes()
    back = write_local_waypoints(wide_turns.folder / "back.waypoints",
                                 [(0.0, 0.0), (10.0, 0.0), (0.0, 0.1)])
    status, _, err = wide_turns.cli("upload", str(back), process=True)
    assert status == 1, err
    assert "MAV_MISSION_INVALID" in err
    assert "path cannot be built" in err
    # the corner at item 1 (10, 0), by its seq as ground stations count, and its line
    assert "at item 1 (line 3)" in err, err
    assert "at waypoint" not in err, err  # (the path index the core would say)
    assert wide_turns.store.path.read_bytes() == on_disk
