"""The engage and restart rules (service/control/engagement.py), rule by rule."""

from __future__ import annotations

import pytest
from neurotrack.service.control.engagement import (
    ALREADY_ENGAGED,
    HELD,
    NO_MODES,
    NOT_ENGAGED_HERE,
    Engagement,
    MissionOrigin,
    OnStart,
)
from neurotrack.service.transports.base import VehicleStatus

GUIDED_ARMED = VehicleStatus(guided=True, armed=True, mode_name="GUIDED", stamp_s=0.0)
GUIDED_DISARMED = VehicleStatus(guided=True, armed=False, mode_name="GUIDED", stamp_s=0.0)
MANUAL_ARMED = VehicleStatus(guided=False, armed=True, mode_name="MANUAL", stamp_s=0.0)
HOLD_ARMED = VehicleStatus(guided=False, armed=True, mode_name="HOLD", stamp_s=0.0)


def test_a_daemon_started_under_a_guided_armed_vehicle_does_not_drive_it() -> None:
    rules = Engagement()
    rules.on_vehicle(GUIDED_ARMED)
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.refusal() == ALREADY_ENGAGED


def test_selecting_another_mode_and_guided_again_engages() -> None:
    rules = Engagement()
    rules.on_vehicle(GUIDED_ARMED)
    rules.on_vehicle(HOLD_ARMED)
    assert rules.refusal() == NOT_ENGAGED_HERE
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.refusal() is None


def test_arming_in_guided_after_the_daemon_is_up_engages() -> None:
    rules = Engagement()
    rules.on_vehicle(GUIDED_DISARMED)
    assert rules.refusal() == NOT_ENGAGED_HERE
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.refusal() is None


def test_an_engagement_survives_a_silent_link_and_ends_when_the_vehicle_leaves_guided() -> None:
    rules = Engagement()
    rules.on_vehicle(MANUAL_ARMED)
    rules.on_vehicle(GUIDED_ARMED)
    # (a cable pulled for 20 s: no status at all, then the vehicle as it was)
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.refusal() is None
    rules.on_vehicle(MANUAL_ARMED)
    rules.on_vehicle(GUIDED_ARMED)  # the pilot selected GUIDED again: engaged again
    assert rules.refusal() is None


def test_a_reboot_ends_the_engagement_and_auto_engage_alone_renews_it() -> None:
    plain, auto = Engagement(), Engagement(auto_engage=True)
    for rules in (plain, auto):
        rules.on_vehicle(MANUAL_ARMED)
        rules.on_vehicle(GUIDED_ARMED)
    assert plain.on_vehicle(GUIDED_DISARMED, rebooted=True) is False
    assert auto.on_vehicle(GUIDED_DISARMED, rebooted=True) is True
    assert plain.refusal() == auto.refusal() == NOT_ENGAGED_HERE


def test_a_reboot_without_an_engagement_in_force_asks_auto_engage_for_nothing() -> None:
    rules = Engagement(auto_engage=True)
    rules.on_vehicle(MANUAL_ARMED)
    assert rules.on_vehicle(GUIDED_DISARMED, rebooted=True) is False


def test_auto_engage_never_acts_on_the_mission_found_at_start_up() -> None:
    rules = Engagement(OnStart.RESTART, auto_engage=True)
    assert rules.on_mission(MissionOrigin.STORED, has_waypoints=True) is False
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.refusal() == ALREADY_ENGAGED


def test_an_upload_with_auto_engage_engages_a_vehicle_left_guided_and_armed() -> None:
    rules = Engagement(auto_engage=True)
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=True) is False  # engaged
    assert rules.refusal() is None


def test_an_upload_with_auto_engage_asks_to_engage_a_vehicle_that_is_not() -> None:
    rules = Engagement(auto_engage=True)
    rules.on_vehicle(MANUAL_ARMED)
    assert rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=True) is True
    assert rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=False) is False


def test_an_upload_before_the_vehicle_is_heard_counts_with_auto_engage() -> None:
    rules = Engagement(auto_engage=True)
    assert rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=True) is True
    rules.on_vehicle(GUIDED_ARMED)  # it turned out engaged already
    assert rules.refusal() is None


def test_an_upload_without_auto_engage_does_not_engage() -> None:
    rules = Engagement()
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=True) is False
    assert rules.refusal() == ALREADY_ENGAGED


@pytest.mark.parametrize(("on_start", "held"), [
    (OnStart.HOLD, True), (OnStart.RESUME, False), (OnStart.RESTART, False)])
def test_the_stored_mission_is_held_only_with_on_start_hold(on_start: OnStart,
                                                            held: bool) -> None:
    rules = Engagement(on_start)
    rules.on_mission(MissionOrigin.STORED, has_waypoints=True)
    rules.on_vehicle(MANUAL_ARMED)
    rules.on_vehicle(GUIDED_ARMED)
    assert rules.refusal() == (HELD if held else None)


def test_a_mission_command_releases_a_held_mission() -> None:
    rules = Engagement(OnStart.HOLD)
    rules.on_mission(MissionOrigin.STORED, has_waypoints=True)
    rules.on_vehicle(MANUAL_ARMED)
    rules.on_vehicle(GUIDED_ARMED)
    rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=True)  # e.g. a set-current
    assert rules.refusal() is None


def test_a_link_without_modes_is_engaged_by_a_mission_command_only() -> None:
    rules = Engagement(OnStart.RESTART, has_modes=False)
    can_alive = VehicleStatus(guided=True, armed=True, mode_name="CAN", stamp_s=0.0)
    rules.on_mission(MissionOrigin.STORED, has_waypoints=True)
    rules.on_vehicle(can_alive)
    assert rules.refusal() == NO_MODES
    assert rules.on_mission(MissionOrigin.COMMANDED, has_waypoints=True) is False
    assert rules.refusal() is None
