"""``neurotrack plot MISSION_FILE``: the previewed path is the one the daemon builds."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from neurotrack.service.cli.preview import PreviewError, build_preview, table
from neurotrack.service.config import load_config
from neurotrack.service.control.scheduler import TickTiming
from neurotrack.service.daemon import build_control
from neurotrack.service.mission.files import parse_file, read_mission_file
from neurotrack.service.mission.model import build_mission
from neurotrack.service.transports.base import PoseSample, VehicleStatus

from neurotrack.cli import _plot_kind, _positionals
from neurotrack.geometry import Pose
from neurotrack.waypoints import WaypointPath

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
CONFIG = load_config(None)


def _daemon_path(file_name: str, start: Pose) -> WaypointPath:
    """The path the daemon's control loop builds for a mission, engaged at ``start``."""
    loop = build_control(CONFIG)  # paths built inside the tick, as a test can wait for
    mission = build_mission(read_mission_file(EXAMPLES / file_name).items, None, 1e4)
    loop.set_mission(mission.waypoints_enu, mission.start_index)
    # The operator selects GUIDED after the daemon is up (the engage rules).
    loop.on_vehicle(VehicleStatus(guided=False, armed=True, mode_name="MANUAL", stamp_s=0.0))
    loop.on_vehicle(VehicleStatus(guided=True, armed=True, mode_name="GUIDED", stamp_s=0.0))
    loop.on_pose(PoseSample(start, stamp_s=0.0))
    loop.tick(TickTiming(index=0, deadline_s=0.0, now_s=0.0, jitter_s=0.0, missed=0, dt_s=0.02))
    governor = loop.reference.governor
    assert governor is not None
    return governor.path


@pytest.mark.parametrize("start", [Pose(0.0, 0.0, 0.0), Pose(3.0, -4.0, 2.0)],
                         ids=["at the origin", "off the path"])
def test_the_preview_is_the_path_the_daemon_builds(start: Pose) -> None:
    preview = build_preview(read_mission_file(EXAMPLES / "square_local.yaml"), CONFIG, start)
    daemon = _daemon_path("square_local.yaml", start)
    assert preview.path.length_m == daemon.length_m
    assert preview.path.duration_s == daemon.duration_s
    assert preview.path.waypoint_s == daemon.waypoint_s
    for k in range(50):
        s = daemon.length_m * k / 49
        assert preview.path.geometry_at_s(s) == daemon.geometry_at_s(s)
        assert preview.path.speed_at_s(s) == daemon.speed_at_s(s)


def test_the_table_counts_items_as_ground_stations_do() -> None:
    preview = build_preview(read_mission_file(EXAMPLES / "square_global.plan"), CONFIG)
    assert preview.seqs == (1, 2, 3, 4, 5)  # item 0 is the plan's home
    rows = table(preview).splitlines()
    assert rows[0].startswith(f"{EXAMPLES / 'square_global.plan'}: 5 waypoints from (0.00, "
                              "0.00)")
    assert [row.split()[0] for row in rows[2:]] == ["1", "2", "3", "4", "5"]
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
