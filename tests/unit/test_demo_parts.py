"""The demo's parts on their own: the accuracy check, the mission reader, the exit
verdict and the status line. (The process group runs real children in
tests/sitl/test_demo_procs.py; the telemetry watcher meets UDP in
tests/contract/test_demo_watcher.py.)"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from neurotrack.sim import demo_check
from neurotrack.sim.demo_progress import Telemetry, progress_bar, status_line
from neurotrack.sim.logfiles import GROUNDTRUTH_COLUMNS, LogTable, read_log
from neurotrack.sim.mission_file import MissionFileError, read_local_waypoints

os.environ.setdefault("MAVLINK20", "1")

ROOT = Path(__file__).resolve().parents[2]
BUILTIN_MISSION = ROOT / "sim" / "data" / "demo_mission.waypoints"


def _truth(tmp_path: Path, xs: list[float], ys: list[float], v_end: float = 0.0) -> LogTable:
    lines = [",".join(GROUNDTRUTH_COLUMNS)]
    for i, (x, y) in enumerate(zip(xs, ys, strict=True)):
        v = v_end if i == len(xs) - 1 else 1.0
        lines.append(f"{0.1 * i},{x},{y},0,{v},0,{v},0,GUIDED,1")
    path = tmp_path / "truth.csv"
    path.write_text("\n".join(lines) + "\n")
    return read_log(path)


def test_a_waypoint_between_two_logged_positions_counts_as_passed(tmp_path: Path) -> None:
    #   0 ------------- 10   (logged only at the ends), waypoint at (5, 0.2)
    truth = _truth(tmp_path, [0.0, 10.0], [0.0, 0.0])
    (p,) = demo_check.waypoint_passes(truth, [(5.0, 0.2)])
    assert p.miss_m == pytest.approx(0.2)


def test_waypoints_are_checked_in_order_so_a_crossing_path_cannot_pass_a_late_one_early(
    tmp_path: Path,
) -> None:
    #  path: (0,0) -> (4,0) -> (4,4) -> (2,4) ; waypoint 3 at (1,0) lies on the first leg
    xs = [0.0, 1.0, 2.0, 3.0, 4.0, 4.0, 4.0, 3.0, 2.0]
    ys = [0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 4.0, 4.0, 4.0]
    truth = _truth(tmp_path, xs, ys)
    passes = demo_check.waypoint_passes(truth, [(4.0, 0.0), (4.0, 4.0), (1.0, 0.0)])
    assert [p.miss_m for p in passes[:2]] == [pytest.approx(0.0), pytest.approx(0.0)]
    assert passes[2].miss_m == pytest.approx(math.hypot(1.0, 4.0))
    assert not passes[2].ok
    assert [p.index for p in passes] == [0, 1, 2]  # mission seqs, as the daemon says them


def test_a_rover_that_stops_short_of_the_last_waypoint_fails(tmp_path: Path) -> None:
    truth = _truth(tmp_path, [0.0, 2.0, 4.0, 5.6], [0.0, 0.0, 0.0, 0.0])
    verdict = demo_check.judge(truth, None, [(2.0, 0.0), (6.0, 0.0)])
    assert not verdict.ok
    assert any("stopped 0.40 m from the last waypoint" in f for f in verdict.failures)


def test_a_rover_still_moving_at_the_end_fails(tmp_path: Path) -> None:
    truth = _truth(tmp_path, [0.0, 2.0, 4.0, 6.0], [0.0, 0.0, 0.0, 0.0], v_end=0.5)
    verdict = demo_check.judge(truth, None, [(2.0, 0.0), (6.0, 0.0)])
    assert verdict.failures == ("still moving at 0.50 m/s when the run ended",)


def test_a_rover_that_drives_the_mission_passes_and_the_table_lists_every_waypoint(
    tmp_path: Path,
) -> None:
    xs = list(np.linspace(0.0, 6.0, 61))
    truth = _truth(tmp_path, xs, [0.1] * 61)
    verdict = demo_check.judge(truth, None, [(2.0, 0.0), (6.0, 0.0)])
    assert verdict.ok, verdict.failures
    table = demo_check.format_table(verdict)
    assert "worst waypoint miss (ground truth)" in table
    assert table.count(" yes") == 2


def test_the_builtin_mission_is_read_in_enu_and_turns_gently() -> None:
    points = read_local_waypoints(BUILTIN_MISSION)
    assert points[0] == (4.0, 0.0)  # the file says x (north) 0, y (east) 4
    assert len(points) >= 4
    # Every turn at most 60 deg, so corner rounding cannot eat the waypoint tolerance.
    pts = [(0.0, 0.0), *points]
    for a, b, c in zip(pts, pts[1:], pts[2:], strict=False):
        h1 = math.atan2(b[1] - a[1], b[0] - a[0])
        h2 = math.atan2(c[1] - b[1], c[0] - b[0])
        turn = abs(math.remainder(h2 - h1, 2 * math.pi))
        assert turn <= math.radians(60.0), (a, b, c)


def test_mission_reader_names_the_line_of_an_item_it_cannot_use(tmp_path: Path) -> None:
    path = tmp_path / "m.waypoints"
    path.write_text("QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t1\t2\t0\t1\n"
                    "1\t0\t3\t16\t0\t0\t0\t0\t47.1\t8.2\t10\t1\n")
    with pytest.raises(MissionFileError, match=r"line 3: frame 3 command 16"):
        read_local_waypoints(path)


def test_the_demo_fails_when_the_daemon_or_simulator_did_not_exit_cleanly() -> None:
    from neurotrack.sim.demo import _stop_failure

    assert _stop_failure({"daemon": 0, "simulator": 0, "upload": 0}) is None
    assert "daemon exited with status -9" in str(_stop_failure({"daemon": -9, "simulator": 0}))
    assert "simulator exited with status 1" in str(_stop_failure({"daemon": 0, "simulator": 1}))


def test_mission_is_not_done_before_the_daemon_has_tracked() -> None:
    tele = Telemetry({"NT_PROG": 1.0, "NT_STATE": 3.0}, (), 1.0, seen_tracking=False)
    assert not tele.mission_done


def test_status_line_shows_progress_waypoint_and_state() -> None:
    tele = Telemetry({"NT_PROG": 0.5, "NT_STATE": 1.0, "NT_WP": 2.0, "NT_XTRACK": 0.123},
                     (), 1.0, seen_tracking=True)
    line = status_line(tele, 3.25, 8)
    assert progress_bar(0.5, width=24) in line
    assert " 50%" in line
    assert "tracking" in line
    assert "item 2/7" in line  # NT_WP is the seq; 8 waypoints are items 0..7
    assert "0.12 m" in line
    assert progress_bar(None) == "[" + "-" * 24 + "]"
    assert progress_bar(7.0, width=4) == "[####]"
