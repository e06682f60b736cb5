"""The parameter protocol on 1/191, and when a change reaches the control loop.

Messages are packed and parsed as a ground station's would be; the control loop is
the daemon's own, fed poses and heartbeats on a fake clock.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.control.scheduler import RateScheduler
from neurotrack.service.control.tick import ControlLoop
from neurotrack.service.daemon import build_control
from neurotrack.service.live_params import LiveParameters
from neurotrack.service.mavlink.params import ParamServer
from neurotrack.service.parameters import params_path
from neurotrack.service.transports.base import PoseSample, VehicleStatus
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.geometry import Pose
from neurotrack.link.clock import FakeClock
from tests.recording_link import RecordingLink

DT = 0.02


def _from_gcs(msg: Any) -> Any:
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(mavlink2.MAVLink(None, 255, 190)))[0]


class Rig:
    """The daemon's parameter path: live parameters over a real control loop, served."""

    def __init__(self, tmp_path: Path) -> None:
        self.live = LiveParameters(load_config(None, {"storage.state_dir": str(tmp_path)}))
        self.control: ControlLoop = build_control(self.live.config, defer_builds=False)
        self.live.attach(self.control)
        self.asker, self.other = RecordingLink(), RecordingLink()
        self.texts: list[tuple[str, int]] = []

        def send_text(text: str, severity: int, links: Any = None) -> None:
            self.texts.append((text, severity))

        self.server = ParamServer(self.live.table, value=self.live.value, set=self.live.set,
                                  links=[self.asker, self.other], send_text=send_text)
        self.clock = FakeClock(10.0)
        # The operator selects GUIDED after the daemon is up (the engage rules).
        self.control.on_vehicle(VehicleStatus(False, True, "MANUAL", self.clock.now()))
        self.sched = RateScheduler(1.0 / DT, self.clock.now())

    def feed(self, msg: Any) -> None:
        self.server.handle(_from_gcs(msg), self.asker)

    def set(self, name: str, value: float) -> None:
        self.feed(mavlink2.MAVLink_param_set_message(1, 191, name.encode(), value, 9))

    def tick(self, pose: Pose) -> str:
        now = self.clock.now()
        self.control.on_vehicle(VehicleStatus(True, True, "GUIDED", now))
        self.control.on_pose(PoseSample(pose, now))
        self.live.apply_pending()  # what the daemon does between ticks
        record = self.control.tick(self.sched.on_wake(now))
        self.clock.advance(DT)
        return record.state


def test_a_list_request_gets_every_parameter_with_its_index_and_the_count(
        tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(mavlink2.MAVLink_param_request_list_message(1, 191))
    got = [m for m in rig.asker.messages if m.get_type() == "PARAM_VALUE"]
    assert [m.param_index for m in got] == list(range(len(rig.live.table)))
    assert {m.param_count for m in got} == {len(rig.live.table)}
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in got} == {(1, 191)}
    assert {m.param_type for m in got} == {mavlink2.MAV_PARAM_TYPE_REAL32}
    assert rig.asker.values()["LIM_SPEED"] == pytest.approx(1.0)
    assert rig.other.messages == []  # answered on the asking link only


def test_a_list_request_to_every_component_is_answered_too(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(mavlink2.MAVLink_param_request_list_message(1, 0))
    assert len(rig.asker.values()) == len(rig.live.table)
    rig.asker.messages.clear()
    rig.feed(mavlink2.MAVLink_param_request_list_message(1, 1))  # the autopilot's
    rig.feed(mavlink2.MAVLink_param_request_list_message(2, 191))  # another system's
    assert rig.asker.messages == []


def test_a_read_by_name_or_index_gets_that_one_and_an_unknown_one_nothing(
        tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(mavlink2.MAVLink_param_request_read_message(1, 191, b"PATH_CRUISE", -1))
    index = rig.live.table.index("CTRL_K2")
    rig.feed(mavlink2.MAVLink_param_request_read_message(1, 191, b"", index))
    rig.feed(mavlink2.MAVLink_param_request_read_message(1, 191, b"NO_SUCH", -1))
    rig.feed(mavlink2.MAVLink_param_request_read_message(1, 191, b"", 999))
    assert rig.asker.values() == {"PATH_CRUISE": pytest.approx(0.8), "CTRL_K2": 5.0}


def test_an_accepted_set_is_echoed_on_every_link_kept_and_says_when_it_applies(
        tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.set("LIM_SPEED", 0.9)
    for link in (rig.asker, rig.other):
        assert link.values() == {"LIM_SPEED": pytest.approx(0.9)}
    assert rig.control.limiter.limits.max_speed_mps == 0.9  # limits: at once
    assert rig.control.safety.params.max_speed_mps == 0.9
    assert rig.texts == [("neurotrack: LIM_SPEED = 0.9 m/s, applies now", 6)]
    assert params_path(rig.live.config).read_text().count('"limits.max_speed_mps": 0.9') == 1


def test_a_refused_set_echoes_the_old_value_and_says_why(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.set("LIM_SPEED", 25.0)
    for link in (rig.asker, rig.other):
        assert link.values() == {"LIM_SPEED": pytest.approx(1.0)}
    (text, severity), = rig.texts
    assert severity == mavlink2.MAV_SEVERITY_WARNING
    assert "LIM_SPEED = 25: limits.max_speed_mps: must be <= 20 m/s, got 25" in text
    assert text.endswith("(kept 1)")
    assert rig.control.limiter.limits.max_speed_mps == 1.0
    assert not params_path(rig.live.config).exists()


def test_a_set_of_a_name_we_do_not_have_is_named_back(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.set("LIM_SPED", 0.5)
    assert rig.asker.values() == {}
    assert rig.texts == [("neurotrack: no parameter 'LIM_SPED' (PARAM_SET ignored)", 4)]


def test_a_set_for_another_component_is_not_ours(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.feed(mavlink2.MAVLink_param_set_message(1, 1, b"LIM_SPEED", 0.5, 9))
    rig.feed(mavlink2.MAVLink_param_set_message(1, 0, b"LIM_SPEED", 0.5, 9))
    assert rig.asker.messages == []
    assert rig.live.config.limits.max_speed_mps == 1.0


def test_a_controller_change_waits_until_the_daemon_is_not_tracking(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.control.set_mission([(20.0, 0.0)], 0)
    pose = Pose(0.0, 0.0, 0.0)
    for _ in range(100):
        if rig.tick(pose) == "tracking":
            break
    assert rig.control.state.name == "TRACKING"
    before = rig.control.tracker
    rig.set("CTRL_K2", 7.0)
    assert rig.texts[-1][0] == ("neurotrack: CTRL_K2 = 7 1/m^2, applies when the daemon is "
                                "not tracking")
    for _ in range(50):
        assert rig.tick(pose) == "tracking"
        assert rig.control.tracker is before  # never swapped under a moving rover
    rig.control.on_vehicle(VehicleStatus(False, True, "HOLD", rig.clock.now()))  # pilot: HOLD
    rig.control.tick(rig.sched.on_wake(rig.clock.now()))
    assert rig.live.apply_pending() == "now"
    assert rig.control.tracker is not before
    assert getattr(rig.control.tracker, "params").k2 == 7.0  # noqa: B009


def test_a_path_change_while_tracking_rebuilds_the_path_from_the_rover(tmp_path: Path) -> None:
    rig = Rig(tmp_path)
    rig.control.set_mission([(20.0, 0.0), (20.0, 10.0)], 0)
    pose = Pose(0.0, 0.0, 0.0)
    for _ in range(100):
        if rig.tick(pose) == "tracking":
            break
    assert rig.control.state.name == "TRACKING"
    for _ in range(200):  # drive along, on the reference
        ref = rig.control.reference.governor
        assert ref is not None
        pose = ref.desired().pose
        rig.tick(pose)
    old = rig.control.reference.governor
    rig.set("PATH_CRUISE", 0.4)
    assert rig.texts[-1][0].endswith("applies now: the path is built again from the rover")
    rig.tick(pose)
    new = rig.control.reference.governor
    assert new is not None
    assert new is not old
    assert new.path.limits.cruise_speed_mps == 0.4
    start = new.path.sample(0.0)
    assert (start.x, start.y) == pytest.approx((pose.x, pose.y))  # from the rover


def test_a_flood_of_sets_and_lists_is_cut_to_the_limits_and_counted(tmp_path: Path) -> None:
    from neurotrack.service.mavlink.params import LIST_INTERVAL_S, SET_BURST, SET_RATE_HZ

    rig = Rig(tmp_path)
    now = [0.0]
    server = ParamServer(rig.live.table, value=rig.live.value, set=rig.live.set,
                         links=[rig.asker], send_text=lambda *a: None,
                         clock=lambda: now[0])
    for k in range(1000):  # one instant: a stranger's burst
        value = 0.5 + 0.0001 * k
        server.handle(_from_gcs(mavlink2.MAVLink_param_set_message(
            1, 191, b"LIM_SPEED", value, 9)), rig.asker)
        server.handle(_from_gcs(mavlink2.MAVLink_param_request_list_message(1, 191)),
                      rig.asker)
    assert server.sets_accepted + server.sets_refused == SET_BURST
    assert server.dropped == 1000 - SET_BURST + 999  # the sets beyond, every list but one
    now[0] = 1.0  # a second later: the rate's worth again, and one more list
    for _ in range(100):
        server.handle(_from_gcs(mavlink2.MAVLink_param_set_message(
            1, 191, b"LIM_SPEED", 0.7, 9)), rig.asker)
    assert server.sets_accepted + server.sets_refused == SET_BURST + int(SET_RATE_HZ)
    now[0] += LIST_INTERVAL_S
    before = len(rig.asker.messages)
    server.handle(_from_gcs(mavlink2.MAVLink_param_request_list_message(1, 191)), rig.asker)
    assert len(rig.asker.messages) - before == len(rig.live.table)  # the next list, in full
