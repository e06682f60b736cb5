"""Mission semantics: what NAV_WAYPOINT's params and DO_CHANGE_SPEED ask of the path.

Every item the daemon accepts is honoured: a hold time and an acceptance radius
per waypoint, a speed for the legs after a DO_CHANGE_SPEED; anything else is
refused by name, at upload, by the server and by the file readers alike.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from neurotrack.service.mission.files import parse_text
from neurotrack.service.mission.model import (
    MissionRejectedError,
    build_mission,
    check_item,
)
from neurotrack.service.mission.pathcheck import path_problem
from neurotrack.service.mission.protocol import MissionItem
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from pymavlink.dialects.v20 import ardupilotmega as mav

from neurotrack.waypoints import PathLimits, WaypointOptions

WP, SPEED = mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_DO_CHANGE_SPEED
LOCAL, MISSION_FRAME = mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_MISSION
LIMITS = PathLimits(cruise_speed_mps=0.8, turn_radius_m=0.7)


def wp(seq: int, north: float, east: float, hold: float = 0.0, radius: float = 0.0
       ) -> MissionItem:
    return MissionItem(seq, LOCAL, WP, north, east, param1=hold, param2=radius)


def speed(seq: int, mps: float, frame: int = MISSION_FRAME) -> MissionItem:
    return MissionItem(seq, frame, SPEED, 0.0, 0.0, param1=1.0, param2=mps, param3=-1.0)


def test_hold_and_acceptance_radius_become_the_waypoints_options() -> None:
    mission = build_mission([wp(0, 0, 0), wp(1, 0, 10, hold=5.0), wp(2, 10, 10, radius=1.5),
                             wp(3, 10, 0, hold=math.nan, radius=math.nan)], None, 1e4)
    assert mission.waypoint_options == (
        WaypointOptions(), WaypointOptions(hold_s=5.0), WaypointOptions(accept_radius_m=1.5),
        WaypointOptions())  # NaN: unset, as MAVLink means it


def test_a_speed_change_applies_from_the_next_leg_on_until_changed_again() -> None:
    #  wp0 --0.8--> wp2 --0.4--> wp3 --0.4--> wp5 --(default)--> wp7 --(no change)--> wp9
    items = [wp(0, 0, 0), speed(1, 0.8), wp(2, 0, 10), speed(3, 0.4), wp(4, 0, 20),
             wp(5, 0, 30), speed(6, -2.0), wp(7, 0, 40), speed(8, -1.0), wp(9, 0, 50)]
    mission = build_mission(items, None, 1e4)
    assert mission.waypoint_seqs == (0, 2, 4, 5, 7, 9)
    assert [o.speed_mps for o in mission.waypoint_options] == [None, 0.8, 0.4, 0.4, None, None]


def test_a_speed_change_before_the_first_waypoint_sets_the_first_leg() -> None:
    home = MissionItem(0, mav.MAV_FRAME_GLOBAL, WP, -35.36, 149.16, 584.0)
    mission = build_mission([home, speed(1, 0.5), wp(2, 0, 10)], None, 1e4)
    assert [o.speed_mps for o in mission.waypoint_options] == [0.5]


def test_starting_at_a_speed_change_starts_at_the_next_waypoint_at_that_speed() -> None:
    mission = build_mission([wp(0, 0, 0), speed(1, 0.3), wp(2, 0, 10), wp(3, 0, 20)],
                            None, 1e4).with_start(1)
    assert mission.start_index == 1  # the waypoint of seq 2
    assert mission.waypoint_options[mission.start_index].speed_mps == 0.3


@pytest.mark.parametrize(("item", "result", "text"), [
    (wp(1, 0, 1, hold=-1.0), mav.MAV_MISSION_INVALID_PARAM1, "hold time (param1) -1 s"),
    (wp(1, 0, 1, radius=-0.5), mav.MAV_MISSION_INVALID_PARAM2, "acceptance radius (param2)"),
    (speed(1, 0.0), mav.MAV_MISSION_INVALID_PARAM2, "speed (param2) 0 m/s"),
    (speed(1, -3.0), mav.MAV_MISSION_INVALID_PARAM2, "-1 (no change) or -2"),
    (MissionItem(1, LOCAL, mav.MAV_CMD_DO_JUMP, 0, 0, param1=1, param2=3),
     mav.MAV_MISSION_UNSUPPORTED, "MAV_CMD_DO_JUMP (177) is not supported"),
    (MissionItem(1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0),
     mav.MAV_MISSION_UNSUPPORTED, "MAV_CMD_NAV_RETURN_TO_LAUNCH (20) is not supported"),
    (MissionItem(1, MISSION_FRAME, WP, 0, 1), mav.MAV_MISSION_UNSUPPORTED_FRAME, "frame 2"),
])
def test_an_item_that_cannot_be_honoured_is_refused_naming_it(
        item: MissionItem, result: int, text: str) -> None:
    problem = check_item(item)
    assert problem is not None
    assert problem.result == result
    assert text in problem.reason


def test_a_speed_change_in_any_frame_qgroundcontrol_or_mavproxy_use_is_accepted() -> None:
    for frame in (MISSION_FRAME, mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, LOCAL):
        assert check_item(speed(1, 0.5, frame)) is None


def test_a_speed_above_the_rovers_limit_is_refused_naming_item_and_limit() -> None:
    mission = build_mission([wp(0, 0, 0), speed(1, 2.5), wp(2, 0, 10)], None, 1e4)
    problem = path_problem(mission, LIMITS, max_speed_mps=1.0)
    assert problem == (mav.MAV_MISSION_INVALID_PARAM2,
                       "item 1: MAV_CMD_DO_CHANGE_SPEED 2.5 m/s is faster than "
                       "limits.max_speed_mps (1 m/s)")
    assert path_problem(mission, LIMITS, max_speed_mps=2.5) is None


def test_a_hold_makes_an_out_and_back_mission_drivable() -> None:
    there_and_back = [wp(0, 0, 0), wp(1, 0, 10), wp(2, 0.5, 0)]
    assert path_problem(build_mission(there_and_back, None, 1e4), LIMITS) is not None
    there_and_back[1] = wp(1, 0, 10, hold=1.0)
    assert path_problem(build_mission(there_and_back, None, 1e4), LIMITS) is None


def test_the_server_accepts_a_speed_change_and_refuses_a_jump_keeping_the_old_mission(
        tmp_path: Path) -> None:
    store = MissionStore(tmp_path / "mission.json")
    got: list[object] = []
    server = MissionServer(store=store, origin=lambda: None, on_mission=got.append,
                           clock=lambda: 0.0)
    sent: list[object] = []

    class Link:
        def send(self, msg: object) -> None:
            sent.append(msg)

    link = Link()  # one station: the server keys an upload by its link

    def upload(items: list[MissionItem]) -> int:
        sent.clear()
        gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)

        def feed(msg: object) -> None:
            server.handle(gcs.decode(bytearray(msg.pack(gcs))), link)  # type: ignore[attr-defined]

        feed(mav.MAVLink_mission_count_message(1, 191, len(items), 0))
        for item in items:
            feed(item.to_float_message(1, 191))
        acks = [m for m in sent if m.get_type() == "MISSION_ACK"]  # type: ignore[attr-defined]
        return int(acks[-1].type)  # type: ignore[attr-defined]

    assert upload([wp(0, 0, 0), speed(1, 0.5), wp(2, 0, 10, hold=2.0)]) == 0
    stored = store.load()
    assert stored is not None
    assert [o.speed_mps for o in stored.waypoint_options] == [None, 0.5]
    assert stored.waypoint_options[1].hold_s == 2.0
    jump = MissionItem(1, LOCAL, mav.MAV_CMD_DO_JUMP, 0, 0, param1=0, param2=1)
    assert upload([wp(0, 0, 0), jump, wp(2, 0, 10)]) == mav.MAV_MISSION_UNSUPPORTED
    assert store.load() == stored  # the accepted mission is kept


def test_file_keys_mean_the_same_as_the_params_they_become() -> None:
    yaml_text = ("frame: local\nwaypoints:\n  - {x: 0, y: 0}\n"
                 "  - {x: 4, y: 0, hold_s: 5.0, accept_radius_m: 0.5}\n  - [4, 4]\n")
    wpl_text = ("QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
                "1\t0\t1\t16\t5.0\t0.5\t0\t0\t0\t4\t0\t1\n2\t0\t1\t16\t0\t0\t0\t0\t4\t4\t0\t1\n")
    for text, fmt in ((yaml_text, "yaml"), (wpl_text, "wpl")):
        mission = build_mission(parse_text(text, fmt), None, 1e4)
        assert mission.waypoint_options[1] == WaypointOptions(hold_s=5.0, accept_radius_m=0.5)


def test_a_wpl_file_with_a_speed_change_reads_and_a_jump_is_refused_by_name() -> None:
    head = "QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
    good = head + "1\t0\t2\t178\t1\t0.4\t-1\t0\t0\t0\t0\t1\n2\t0\t1\t16\t0\t0\t0\t0\t0\t9\t0\t1\n"
    assert [it.command for it in parse_text(good, "wpl")] == [WP, SPEED, WP]
    bad = head + "1\t0\t2\t177\t1\t3\t0\t0\t0\t0\t0\t1\n"
    with pytest.raises(ValueError, match=r"MAV_CMD_DO_JUMP \(177\) is not supported"):
        parse_text(bad, "wpl")


def test_a_rejected_item_raises_with_its_result_from_build_mission() -> None:
    with pytest.raises(MissionRejectedError) as info:
        build_mission([wp(0, 0, 0), wp(1, 0, 1, hold=-2.0)], None, 1e4)
    assert info.value.result == mav.MAV_MISSION_INVALID_PARAM1


def test_a_path_error_names_the_item_by_its_seq_as_ground_stations_count() -> None:
    home = MissionItem(0, mav.MAV_FRAME_GLOBAL, WP, -35.36, 149.16, 584.0)
    reversal = [home, wp(1, 0, 0), speed(2, 0.5), wp(3, 0, 10), wp(4, 0.5, 0)]
    problem = path_problem(build_mission(reversal, None, 1e4), LIMITS)
    assert problem is not None
    assert "at item 3," in problem[1]  # the seq, not the waypoint's index (1)


def test_a_server_following_another_source_refuses_changes_and_shows_that_mission(
        tmp_path: Path) -> None:
    why = "mission.source is autopilot: upload to the autopilot (1/1)"
    store = MissionStore(tmp_path / "mission.json")
    store.save(build_mission([wp(0, 0, 0), wp(1, 0, 5)], None, 1e4))  # an old daemon mission
    got: list[object] = []
    server = MissionServer(store=store, origin=lambda: None, on_mission=got.append,
                           clock=lambda: 0.0, refuse_changes=why)
    assert server.current is None  # the stored mission is not the one followed
    sent: list[object] = []

    class Link:
        def send(self, msg: object) -> None:
            sent.append(msg)

    link, gcs = Link(), mav.MAVLink(None, srcSystem=255, srcComponent=190)

    def feed(msg: object) -> None:
        server.handle(gcs.decode(bytearray(msg.pack(gcs))), link)  # type: ignore[attr-defined]

    for msg in (mav.MAVLink_mission_count_message(1, 191, 2, 0),
                mav.MAVLink_mission_clear_all_message(1, 191, 0),
                mav.MAVLink_mission_set_current_message(1, 191, 1)):
        feed(msg)
    acks = [m.type for m in sent if m.get_type() == "MISSION_ACK"]  # type: ignore[attr-defined]
    assert acks == [mav.MAV_MISSION_DENIED, mav.MAV_MISSION_DENIED]
    texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]  # type: ignore[attr-defined]
    assert len(texts) >= 3
    assert got == []
    followed = build_mission([wp(0, 0, 0), wp(1, 3, 4), wp(2, 6, 0)], None, 1e4)
    server.show(followed)
    sent.clear()
    feed(mav.MAVLink_mission_request_list_message(1, 191, 0))
    assert [m.count for m in sent if m.get_type() == "MISSION_COUNT"] == [3]  # type: ignore[attr-defined]
