"""Waypoint file readers and writers: frames, validation with line numbers, round trips."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from neurotrack.service.mission.files import (
    WaypointFileError,
    detect_format,
    format_items,
    parse_file,
    parse_text,
    read_waypoint_file,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def test_yaml_local_x_east_y_north_becomes_local_ned_items() -> None:
    items = parse_text("frame: local\nwaypoints:\n  - {x: 3.0, y: 4.0, hold_s: 2}\n", "yaml")
    (item,) = items
    assert (item.frame, item.command) == (1, 16)  # MAV_FRAME_LOCAL_NED, NAV_WAYPOINT
    assert (item.x, item.y) == (4.0, 3.0)  # NED: x north, y east
    assert item.param1 == 2.0


def test_csv_local_uses_the_same_enu_convention_as_yaml() -> None:
    csv_items = parse_text("x,y\n3,4\n-1,2.5\n", "csv")
    yaml_items = parse_text("frame: local\nwaypoints: [[3, 4], [-1, 2.5]]\n", "yaml")
    assert csv_items == yaml_items


def test_wpl_local_lines_are_mavlink_ned_verbatim() -> None:
    items = parse_text("QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t4.0\t3.0\t0\t1\n", "wpl")
    assert (items[0].x, items[0].y) == (4.0, 3.0)
    assert items == parse_text("frame: local\nwaypoints: [[3, 4]]\n", "yaml")


def test_global_yaml_and_csv_get_a_home_item_that_is_not_driven() -> None:
    yaml_items = parse_text(
        "frame: global\nhome: {lat: 1.0, lon: 2.0, alt: 50}\nwaypoints:\n  - [1.0001, 2.0]\n",
        "yaml")
    assert [(it.seq, it.frame, it.is_home) for it in yaml_items] == [(0, 0, True), (1, 3, False)]
    assert yaml_items[0].z == 50.0
    csv_items = parse_text("lat,lon\n1.0001,2.0\n", "csv")
    assert csv_items[0].is_home
    assert (csv_items[0].x, csv_items[0].y) == (1.0001, 2.0)  # home defaults to the first row


def test_mission_planner_home_with_command_0_reads_as_home() -> None:
    text = ("QGC WPL 110\n0\t1\t0\t0\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\n"
            "1\t0\t3\t16\t0\t0\t0\t0\t-35.3601\t149.16\t0\t1\n")
    items = parse_text(text, "wpl")
    assert items[0].is_home
    assert items[0].command == 16


@pytest.mark.parametrize("path", sorted(EXAMPLES.iterdir()), ids=lambda p: p.name)
def test_every_example_file_reads_cleanly(path: Path) -> None:
    items = read_waypoint_file(path)
    assert len([it for it in items if not it.is_home]) >= 4


def test_local_examples_in_all_three_formats_are_the_same_mission() -> None:
    wpl, yml, csv = (read_waypoint_file(EXAMPLES / f"square_local.{ext}")
                     for ext in ("waypoints", "yaml", "csv"))
    strip = [(it.x, it.y, it.frame) for it in csv]
    assert [(it.x, it.y, it.frame) for it in wpl] == strip == [(it.x, it.y, it.frame) for it in yml]


H = "QGC WPL 110\n"
L0 = "0\t0\t1\t16\t0\t0\t0\t0\t1\t1\t0\t1\n"  # a good local item 0
HOME = "0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"  # a global home item 0

BAD = [
    ("wpl", "QGC WPL 100\n0\t0\t1\t16\t0\t0\t0\t0\t1\t1\t0\t1\n", 1, "bad header"),
    ("wpl", "QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t1\t1\t0\n", 2, "11 fields"),
    ("wpl", H + L0 + "1\t0\t1\t16\t0\t0\t0\t0\tabc\t1\t0\t1\n", 3,
     "x must be a number, got 'abc'"),
    ("wpl", H + HOME + "\n1\t0\t3\t16\t0\t0\t0\t0\t91.5\t1\t0\t1\n", 4,
     "latitude 91.5 is outside"),
    ("wpl", H + "0\t0\t1\t22\t0\t0\t0\t0\t1\t1\t0\t1\n", 2,
     "MAV_CMD_NAV_TAKEOFF (22) is not supported"),
    ("wpl", H + L0 + "2\t0\t1\t16\t0\t0\t0\t0\t1\t1\t0\t1\n", 3, "seq 2 where 1 was expected"),
    ("wpl", "QGC WPL 110\n", None, "empty mission"),
    ("wpl", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35\t149\t0\t1\n", None, "empty mission"),
    ("wpl", "QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\tnan\t1\t0\t1\n", 2, "x is nan"),
    ("wpl", "QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t20000\t1\t0\t1\n", 2, "farther than"),
    ("yaml", "frame: local\nwaypoints:\n  - {x: 1, y: 2}\n  - {x: one, y: 2}\n", 4,
     "x must be a number, got 'one'"),
    ("yaml", "frame: global\nwaypoints:\n  - {lat: 1, lon: 2}\n  - {lat: -95, lon: 2}\n", 4,
     "latitude -95.0 is outside"),
    ("yaml", "frame: local\nwaypoints:\n  - {x: 1, y: 2, z: 3}\n", 3, "unknown key 'z'"),
    ("yaml", "frame: local\nwaypoints:\n  - {x: 1}\n", 3, "missing 'y'"),
    ("yaml", "frame: lokal\nwaypoints: []\n", 1, "frame must be local or global"),
    ("yaml", "frame: local\nwaypoints: []\n", None, "empty mission"),
    ("yaml", "frame: local\nwaypoints:\n  - {x: 1, y: [2\n", 4, "bad YAML"),
    ("yaml", "frame: local\nwaypionts: []\n", 2, "unknown key 'waypionts'"),
    ("csv", "x,z\n1,2\n", 1, "bad header"),
    ("csv", "x,y\n1,2\n3\n", 3, "1 fields; the header has 2"),
    ("csv", "# comment\nx,y\n1,2\n3,north\n", 4, "y must be a number, got 'north'"),
    ("csv", "lat,lon\n10,200\n", 2, "longitude 200.0 is outside"),
    ("csv", "x,y\n", None, "empty mission"),
    ("csv", "x,y\n1,inf\n", 2, "y must be finite"),
]


@pytest.mark.parametrize(("fmt", "text", "line", "message"), BAD)
def test_malformed_file_is_refused_naming_the_line(
    fmt: str, text: str, line: int | None, message: str
) -> None:
    with pytest.raises(WaypointFileError) as info:
        parse_text(text, fmt, "mission")
    assert info.value.line == line
    assert message in info.value.message
    prefix = "mission" if line is None else f"mission:{line}"
    assert str(info.value).startswith(prefix + ":")


def test_format_is_detected_by_extension_or_header(tmp_path: Path) -> None:
    assert detect_format(Path("a.waypoints")) == "wpl"
    assert detect_format(Path("a.YML")) == "yaml"
    assert detect_format(Path("mission"), "QGC WPL 110\n") == "wpl"
    with pytest.raises(WaypointFileError, match="cannot tell the format"):
        detect_format(Path("mission.json"), "{}")


def test_writing_a_home_to_csv_warns_and_mixed_frames_are_refused() -> None:
    items = parse_text("lat,lon\n1,2\n1.001,2\n", "csv")
    _, warnings = format_items(items, "csv")
    assert warnings == ["CSV has no home: the home item was not written"]
    mixed = (*items, parse_text("x,y\n1,1\n", "csv")[0].__class__(3, 1, 16, 1.0, 1.0))
    with pytest.raises(WaypointFileError, match="mixed local and global"):
        format_items(mixed, "yaml")


finite_m = st.floats(min_value=-9000, max_value=9000, allow_nan=False)
finite_lat = st.floats(min_value=-89.9, max_value=89.9, allow_nan=False)
finite_lon = st.floats(min_value=-179.9, max_value=179.9, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(points=st.lists(st.tuples(finite_m, finite_m), min_size=1, max_size=8),
       fmt=st.sampled_from(["wpl", "yaml", "csv"]))
def test_local_missions_survive_write_then_read_exactly(
    points: list[tuple[float, float]], fmt: str
) -> None:
    rows = "".join(f"{x!r},{y!r}\n" for x, y in points)
    items = parse_text("x,y\n" + rows, "csv")
    text, _ = format_items(items, fmt)
    assert parse_text(text, fmt) == items


# within 0.05 deg of the first point: at most ~7.8 km away, inside the 10 km range
near_deg = st.floats(min_value=-0.05, max_value=0.05, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(first=st.tuples(finite_lat, finite_lon),
       offsets=st.lists(st.tuples(near_deg, near_deg), max_size=7),
       fmt=st.sampled_from(["wpl", "yaml"]))
def test_global_missions_with_home_survive_write_then_read_exactly(
    first: tuple[float, float], offsets: list[tuple[float, float]], fmt: str
) -> None:
    points = [first, *((first[0] + a, max(min(first[1] + b, 180.0), -180.0))
                       for a, b in offsets)]
    rows = "".join(f"  - [{lat!r}, {lon!r}]\n" for lat, lon in points)
    items = parse_text("frame: global\nwaypoints:\n" + rows, "yaml")
    text, _ = format_items(items, fmt)
    assert parse_text(text, fmt) == items


def test_windows_files_with_bom_and_crlf_read_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "mp.waypoints"
    text = "QGC WPL 110\r\n0\t1\t0\t16\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\r\n" \
           "1\t0\t3\t16\t0\t0\t0\t0\t-35.3601\t149.16\t0\t1\r\n"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    items = read_waypoint_file(path)
    assert [it.seq for it in items] == [0, 1]


# --- problems in the user's own terms, and the distance from home ------------------------


def test_a_yaml_x_out_of_range_is_reported_as_the_field_the_user_wrote() -> None:
    text = "frame: local\nwaypoints:\n  - {x: 1.0, y: 2.0}\n  - {x: 50000, y: 0}\n"
    with pytest.raises(WaypointFileError) as err:
        parse_text(text, "yaml", "far.yaml")
    assert str(err.value) == (
        "far.yaml:4: x (east) 50000 m is farther than 10000 m from the origin")


def test_a_csv_y_out_of_range_is_reported_as_north() -> None:
    with pytest.raises(WaypointFileError, match=r"^far.csv:3: y \(north\) -20000 m is farther"):
        parse_text("x,y\n0,0\n0,-20000\n", "csv", "far.csv")


@pytest.mark.parametrize(("fmt", "text", "line"), [
    ("yaml", "frame: global\nhome: {lat: -35.36, lon: 149.16}\nwaypoints:\n"
             "  - [-35.3601, 149.16]\n  - [-35.36, 149.71]\n", 5),
    ("wpl", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\n"
            "1\t0\t3\t16\t0\t0\t0\t0\t-35.3601\t149.16\t0\t1\n"
            "2\t0\t3\t16\t0\t0\t0\t0\t-35.36\t149.71\t0\t1\n", 4),
])
def test_a_global_waypoint_50_km_from_home_is_refused_before_anything_is_sent(
        fmt: str, text: str, line: int) -> None:
    with pytest.raises(WaypointFileError) as err:
        parse_text(text, fmt, "far")
    message = str(err.value)
    assert message.startswith(f"far:{line}: waypoint lat -35.3600000, lon 149.7100000 is 49.9 km "
                              "from home (lat -35.3600000, lon 149.1600000)")
    assert "at most 10.0 km from the vehicle's origin" in message


def test_without_a_home_the_first_global_waypoint_is_home_for_the_check() -> None:
    with pytest.raises(WaypointFileError, match=r"^far.csv:3: waypoint .* from home"):
        parse_text("lat,lon\n-35.36,149.16\n-35.36,149.71\n", "csv", "far.csv")


# --- QGroundControl .plan -----------------------------------------------------------------


def _plan(items: list[dict[str, object]], **mission: object) -> str:
    body: dict[str, object] = {"version": 2, "firmwareType": 3, "vehicleType": 10,
                               "plannedHomePosition": [-35.36, 149.16, 584.0], "items": items}
    body.update(mission)
    return json.dumps({"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
                       "mission": body, "geoFence": {}, "rallyPoints": {}})


def _simple(lat: float, lon: float, **extra: object) -> dict[str, object]:
    item: dict[str, object] = {"type": "SimpleItem", "command": 16, "frame": 3,
                               "params": [0, 0, 0, None, lat, lon, 10], "autoContinue": True,
                               "doJumpId": 1}
    item.update(extra)
    return item


def test_a_plan_reads_as_qgroundcontrol_uploads_it_home_first() -> None:
    plan = read_waypoint_file(EXAMPLES / "square_global.plan")
    wpl = read_waypoint_file(EXAMPLES / "square_global.waypoints")
    assert plan[0] == wpl[0]  # plannedHomePosition: the home item, seq 0, MAV_FRAME_GLOBAL
    assert plan[0].is_home
    for a, b in zip(plan[1:], wpl[1:], strict=True):
        assert math.isnan(a.param4)  # QGroundControl's null yaw: unset
        assert dataclasses.replace(a, param4=0.0) == b


def test_a_complex_item_in_a_plan_is_refused_by_name() -> None:
    survey = {"type": "ComplexItem", "complexItemType": "survey", "version": 5}
    text = _plan([_simple(-35.3601, 149.16), survey])
    with pytest.raises(WaypointFileError) as err:
        parse_text(text, "plan", "field.plan")
    assert str(err.value).startswith(
        "field.plan: mission.items[1]: a survey (QGroundControl complex item) is not supported")


def test_a_plan_item_the_daemon_would_refuse_is_named_by_its_place_in_the_plan() -> None:
    text = _plan([_simple(-35.3601, 149.16), _simple(-35.3602, 149.16, command=22)])
    with pytest.raises(WaypointFileError,
                       match=r"^p.plan: mission.items\[1\]: MAV_CMD_NAV_TAKEOFF \(22\) is not"):
        parse_text(text, "plan", "p.plan")


@pytest.mark.parametrize(("text", "message"), [
    ('{"fileType": "Plan", "mission": {', "p.plan:1: bad JSON"),
    (json.dumps({"fileType": "KML"}), 'p.plan: not a QGroundControl plan'),
    (_plan([], version=1), "p.plan: mission.version: mission version 1; only version 2"),
    (_plan([_simple(1, 2)], plannedHomePosition=None),
     "p.plan: mission.plannedHomePosition: want [latitude, longitude, altitude]"),
    (_plan([]), "p.plan: empty mission: no waypoint to drive"),
])
def test_a_plan_that_is_not_one_is_refused_with_a_reason(text: str, message: str) -> None:
    with pytest.raises(WaypointFileError) as err:
        parse_text(text, "plan", "p.plan")
    assert str(err.value).startswith(message)


def test_plan_files_are_found_by_their_extension() -> None:
    assert detect_format(Path("mission.plan")) == "plan"


@pytest.mark.parametrize(("fmt", "text", "message"), [
    ("yaml", "frame: local\nwaypoints:\n  - {x: 0, y: 0}\n  - {x: 5, y: 0, hold_s: -1}\n",
     r"^m.yaml:4: hold_s -1 s must be >= 0$"),
    ("csv", "x,y,accept_radius_m\n0,0,0\n5,0,-2\n",
     r"^m.csv:3: accept_radius_m -2 m must be >= 0$"),
    ("wpl", "QGC WPL 110\n0\t0\t1\t16\t-1\t0\t0\t0\t0\t5\t0\t1\n",
     r"^m.wpl:2: hold time \(param1\) -1 s must be >= 0$"),
])
def test_a_bad_hold_or_radius_is_named_as_the_file_spells_it(fmt: str, text: str,
                                                             message: str) -> None:
    with pytest.raises(WaypointFileError, match=message):
        parse_file(text, fmt, f"m.{fmt}")
