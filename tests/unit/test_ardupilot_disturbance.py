"""The ArduPilot tier flies a mission again only when the machine, not the daemon,
disturbed it (tests/ardupilot/flights.py, ``disturbance``)."""

from __future__ import annotations

from neurotrack.service.control.safety import StopReason

from tests.ardupilot.flights import Flight, disturbance
from tests.ardupilot.missions import SQUARE
from tests.ardupilot.observer import Heartbeat, Observer

_MISSION_END = ("INFO neurotrack.daemon event=state old=tracking new=stopping"
                " reason='mission complete'\n")


def _flight(journal: str, *, sim_s: float = 100.0, wall_s: float = 20.0) -> Flight:
    observer = Observer(0, speedup=5.0)
    observer.heartbeats = [Heartbeat(0.0, 0.0, 0, 15, True), Heartbeat(wall_s, sim_s, 0, 15, True)]
    return Flight("neurotrack", "rover", SQUARE, observer, 1.0, True, daemon_log=journal)


def test_a_flight_that_only_ended_its_mission_at_full_pace_is_not_disturbed() -> None:
    assert disturbance(_flight(_MISSION_END), 5.0) is None


def test_a_stale_pose_stop_disturbs_a_flight() -> None:
    journal = ("WARNING neurotrack.daemon event=state old=tracking new=stopping"
               f" reason='{StopReason.STALE_POSE.value}'\n" + _MISSION_END)
    why = disturbance(_flight(journal), 5.0)
    assert why is not None
    assert StopReason.STALE_POSE.value in why


def test_a_stalled_loop_stop_disturbs_a_flight_whatever_its_detail() -> None:
    journal = ("WARNING neurotrack.daemon event=state old=tracking new=stopping"
               f" reason='{StopReason.STALLED.value}: no tick for 0.41 s'\n" + _MISSION_END)
    assert disturbance(_flight(journal), 5.0) is not None


def test_ardupilot_under_four_fifths_of_the_speed_up_disturbs_a_flight() -> None:
    why = disturbance(_flight(_MISSION_END, sim_s=70.0, wall_s=20.0), 5.0)  # 3.5x
    assert why is not None
    assert "3.50x" in why
