"""``neurotrack plot MISSION_FILE``: the previewed path is the one the daemon builds."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from neurotrack.service.cli.preview import PreviewError, build_preview, table
from neurotrack.service.config import load_config
from neurotrack.service.control.scheduler import TickTiming
from neurotrack.service.daemon import build_control
from neurotrack.service.mission.files import WaypointFile, parse_file, read_mission_file
from neurotrack.service.mission.model import build_mission
from neurotrack.service.transports.base import PoseSample, VehicleStatus

from neurotrack.cli import _plot_kind, _positionals
from neurotrack.geometry import Pose
from neurotrack.waypoints import WaypointPath

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
CONFIG = load_config(None)


def _daemon_path(file: WaypointFile, start: Pose) -> WaypointPath:
    """The path the daemon's control loop builds for a mission, engaged at ``start``.

    The mission is loaded as ``Daemon._load`` loads one: with its waypoints' options
    (holds, radii, leg speeds) and seqs."""
    loop = build_control(CONFIG)  # paths built inside the tick, as a test can wait for
    mission = build_mission(file.items, None, 1e4)
    loop.set_mission(mission.waypoints_enu, mission.start_index, mission.waypoint_options,
                     mission.waypoint_seqs)
    # The operator selects GUIDED after the daemon is up (the engage rules).
    loop.on_vehicle(VehicleStatus(guided=False, armed=True, mode_name="MANUAL", stamp_s=0.0))
    loop.on_vehicle(VehicleStatus(guided=True, armed=True, mode_name="GUIDED", stamp_s=0.0))
    loop.on_pose(PoseSample(start, stamp_s=0.0))
    loop.tick(TickTiming(index=0, deadline_s=0.0, now_s=0.0, jitter_s=0.0, missed=0, dt_s=0.02))
    governor = loop.reference.governor
    assert governor is not None
    return governor.path


# A local mission with every option the daemon honours: an acceptance radius, a speed
# change (item 2: 0.4 m/s from the leg to item 3 on) and a hold.
#
#    item 4 (0,10)  <------  item 3 (10,10), hold 3 s
#                               ^
#    item 0 (0,0)  ------>  item 1 (10,0), radius 0.5 m
OPTIONS_WPL = """QGC WPL 110
0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1
1\t0\t1\t16\t0\t0.5\t0\t0\t0\t10\t0\t1
2\t0\t1\t178\t1\t0.4\t-1\t0\t0\t0\t0\t1
3\t0\t1\t16\t3\t0\t0\t0\t10\t10\t0\t1
4\t0\t1\t16\t0\t0\t0\t0\t10\t0\t0\t1
"""


def _options_file() -> WaypointFile:
    return parse_file(OPTIONS_WPL, "wpl", "options.waypoints")


@pytest.mark.parametrize("start", [Pose(0.0, 0.0, 0.0), Pose(3.0, -4.0, 2.0)],
                         ids=["at the origin", "off the path"])
@pytest.mark.parametrize("name", ["square_local.yaml", "options.waypoints"])
def test_the_preview_is_the_path_the_daemon_builds(start: Pose, name: str) -> None:
    file = (_options_file() if name == "options.waypoints"
            else read_mission_file(EXAMPLES / name))
    preview = build_preview(file, CONFIG, start)
    daemon = _daemon_path(file, start)
    assert preview.path.length_m == daemon.length_m
    assert preview.path.duration_s == daemon.duration_s
    assert preview.path.waypoint_s == daemon.waypoint_s
    for k in range(50):
        s = daemon.length_m * k / 49
        assert preview.path.geometry_at_s(s) == daemon.geometry_at_s(s)
        assert preview.path.speed_at_s(s) == daemon.speed_at_s(s)
    assert preview.path.waypoint_hold_s == daemon.waypoint_hold_s
    assert preview.path.waypoint_accept_m == daemon.waypoint_accept_m


def test_the_preview_stops_for_a_hold_and_drives_a_changed_speed() -> None:
    # (1 m from item 0: a rover standing on it would have it reached, not driven to.)
    preview = build_preview(_options_file(), CONFIG, Pose(-1.0, 0.0, 0.0))
    path = preview.path
    assert preview.seqs == (0, 1, 3, 4)  # item 2 is the speed change, not a place
    at_hold = path.waypoint_s[3]  # [0] is the rover, then items 0, 1, 3, 4
    assert path.speed_at_s(at_hold) == 0.0
    assert path.waypoint_hold_s[3] == 3.0
    assert path.waypoint_accept_m[2] == 0.5
    first_leg_mid = (path.waypoint_s[1] + path.waypoint_s[2]) / 2
    assert path.speed_at_s(first_leg_mid) == pytest.approx(0.8)  # path.cruise_speed_mps
    for leg in (2, 3):  # to item 3, to item 4
        assert path.speed_at_s((path.waypoint_s[leg] + path.waypoint_s[leg + 1]) / 2) == (
            pytest.approx(0.4))
    rows = table(preview).splitlines()
    assert rows[1].split()[-2:] == ["hold", "[s]"]
    item3 = rows[4].split()
    assert (item3[0], item3[4], item3[6]) == ("3", "0.00", "3.0")
    item4_time, item3_time = float(rows[5].split()[5]), float(item3[5])
    # The time at item 4 counts the 3 s wait at item 3 and the 10 m leg at 0.4 m/s.
    assert item4_time - item3_time > 3.0 + 10.0 / 0.4
    assert "at most 0.8 m/s" in rows[0]


def test_a_path_error_names_the_item_by_its_seq_and_line() -> None:
    back = parse_file("QGC WPL 110\n"
                      "0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
                      "1\t0\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
                      "2\t0\t1\t16\t0\t0\t0\t0\t0\t10\t0\t1\n"
                      "3\t0\t1\t16\t0\t0\t0\t0\t0.5\t0\t0\t1\n", "wpl", "back.waypoints")
    with pytest.raises(PreviewError, match=r"turns by 177\.1 deg at item 2 \(line 4\)"):
        build_preview(back, CONFIG, Pose(0.0, 0.0, 0.0))


def test_the_table_counts_items_as_ground_stations_do() -> None:
    preview = build_preview(read_mission_file(EXAMPLES / "square_global.plan"), CONFIG)
    # Item 0 is the plan's home; item 1 is at home too, under the rover: reached at once.
    assert preview.reached_at_start == (1,)
    assert preview.seqs == (2, 3, 4, 5)
    rows = table(preview).splitlines()
    assert rows[0].startswith(f"{EXAMPLES / 'square_global.plan'}: 4 waypoints from (0.00, "
                              "0.00)")
    assert rows[1] == "  (item 1 under the rover at the start: reached, not driven to)"
    assert [row.split()[0] for row in rows[3:]] == ["2", "3", "4", "5"]
    last = rows[-1].split()
    assert float(last[4]) == 0.0  # the rover stops at the last waypoint


def test_the_default_start_faces_the_first_waypoint_away_from_the_origin() -> None:
    text = "x,y\n0,0\n0,10\n"
    preview = build_preview(parse_file(text, "csv", "n.csv"), CONFIG)
    assert preview.start.theta == pytest.approx(math.pi / 2)  # north, toward (0, 10)


def test_a_mission_the_daemon_could_not_drive_is_refused_with_its_reason() -> None:
    out_and_back = parse_file("x,y\n10,0\n0,0\n", "csv", "back.csv")
    with pytest.raises(PreviewError, match=r"^back.csv: the daemon could not drive it: the path t"):
        build_preview(out_and_back, CONFIG, Pose(-5.0, 0.0, 0.0))


@pytest.mark.parametrize(("name", "text", "kind"), [
    ("mission.waypoints", None, "mission"),
    ("mission.plan", None, "mission"),
    ("mission.yaml", None, "mission"),
    ("points.csv", "# square\nx,y\n0,0\n", "mission"),
    ("run-1.csv", "t,state,pose_x\n", "log"),
    ("truth.csv", "t,x,y,theta,v,w,v_cmd,w_cmd,mode,armed\n", "log"),
    ("missing.csv", None, "log"),
    ("other.csv", "time,lat,lon\n", "log"),  # neither: the log plotter names its header
])
def test_plot_tells_mission_files_from_logs(tmp_path: Path, name: str, text: str | None,
                                            kind: str) -> None:
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    assert _plot_kind(str(path)) == kind


def test_plot_looks_only_at_file_arguments_not_at_option_values() -> None:
    args = ["a.waypoints", "-o", "out.png", "--config", "neurotrack.yaml", "--start", "1,2"]
    assert _positionals(args) == ["a.waypoints"]


def test_the_preview_of_a_car_facing_away_shows_it_backing_up_then_its_path() -> None:
    # square_local.yaml's first leg is east; facing west, a car backs up first
    # (path.reverse_start) and the table still lists every item at its own pass.
    file = read_mission_file(EXAMPLES / "square_local.yaml")
    preview = build_preview(file, CONFIG, Pose(0.0, 0.0, math.pi))
    assert preview.backing is not None
    assert (preview.backing.x0, preview.backing.y0) == (0.0, 0.0)
    assert preview.start == preview.backing.end_pose
    text = table(preview)
    assert "backs up 1.88 m first, along a 1.2 m arc from (0.00, 0.00)" in text
    assert len([line for line in text.splitlines() if line.startswith("  ") and
                line.split()[0].isdigit()]) == len(preview.seqs)
    off = load_config(None, {"path.reverse_start": False})
    assert build_preview(file, off, Pose(0.0, 0.0, math.pi)).backing is None
