"""The auto_engage rule, heartbeat by heartbeat: engage a disarmed rover, never fight the pilot."""

from __future__ import annotations

import itertools

import pytest
from neurotrack.service.mavlink.engage import (
    EngagementWatch,
    EngageRefusedError,
    EngageStep,
)
from neurotrack.service.transports.base import VehicleStatus

_CLOCK = itertools.count()  # ArduPilot's default heartbeat: one a second


def status(mode: str, armed: bool, stamp_s: float | None = None) -> VehicleStatus:
    stamp = float(next(_CLOCK)) if stamp_s is None else stamp_s
    return VehicleStatus(guided=mode == "GUIDED", armed=armed, mode_name=mode, stamp_s=stamp)


def run(*statuses: VehicleStatus) -> EngagementWatch:
    watch = EngagementWatch()
    for s in statuses:
        watch.observe(s)
    return watch


def test_a_disarmed_vehicle_is_switched_to_guided_then_armed() -> None:
    assert run(status("MANUAL", False)).next_step(status("MANUAL", False)) is EngageStep.SET_GUIDED
    watch = run(status("MANUAL", False), status("GUIDED", False))
    assert watch.next_step(status("GUIDED", False)) is EngageStep.ARM
    watch.observe(status("GUIDED", True))
    assert watch.next_step(status("GUIDED", True)) is EngageStep.DONE


def test_nothing_is_sent_before_the_vehicle_state_is_known() -> None:
    assert EngagementWatch().next_step(None) is EngageStep.WAIT


def test_a_vehicle_that_never_reached_guided_is_asked_again() -> None:
    # A vehicle that ACKs GUIDED and stays in MANUAL: not a pilot action, retry.
    watch = run(status("MANUAL", False), status("MANUAL", False), status("MANUAL", False))
    assert watch.next_step(status("MANUAL", False)) is EngageStep.SET_GUIDED


@pytest.mark.parametrize("mode", ["MANUAL", "HOLD", "AUTO", "ACRO"])
def test_an_armed_vehicle_in_another_mode_is_left_alone(mode: str) -> None:
    watch = run(status(mode, True))
    with pytest.raises(EngageRefusedError, match=f"armed in {mode}"):
        watch.next_step(status(mode, True))


def test_leaving_guided_during_the_attempt_ends_it_even_if_guided_comes_back() -> None:
    watch = run(status("MANUAL", False), status("GUIDED", False), status("HOLD", False),
                status("GUIDED", False))
    with pytest.raises(EngageRefusedError, match="left GUIDED for HOLD"):
        watch.next_step(status("GUIDED", False))


def test_arming_by_someone_else_in_manual_during_the_attempt_ends_it() -> None:
    watch = run(status("MANUAL", False), status("MANUAL", True))
    with pytest.raises(EngageRefusedError, match="armed in MANUAL"):
        watch.next_step(status("MANUAL", True))


# ------------------------------------------------------- the autopilot's own start-up


def test_no_mode_command_goes_to_a_vehicle_that_is_still_initialising() -> None:
    watch = run(status("INITIALISING", False))
    assert watch.next_step(status("INITIALISING", False)) is EngageStep.WAIT


def test_after_initialising_nothing_is_sent_until_the_mode_has_settled() -> None:
    watch = run(status("INITIALISING", False), status("MANUAL", False))
    assert watch.next_step(status("MANUAL", False)) is EngageStep.WAIT
    watch.observe(status("MANUAL", False))
    watch.observe(status("MANUAL", False))  # three heartbeats in MANUAL: it is up
    assert watch.next_step(status("MANUAL", False)) is EngageStep.SET_GUIDED


def test_the_start_up_s_own_switches_out_of_guided_are_not_a_takeover() -> None:
    # ArduPilot SITL: a GUIDED accepted while INITIALISING, MANUAL when start-up ends,
    # a GUIDED accepted then, MANUAL again from the RC mode switch's first reading
    watch = run(status("INITIALISING", False), status("GUIDED", False), status("MANUAL", False),
                status("GUIDED", False), status("MANUAL", False), status("MANUAL", False),
                status("MANUAL", False))
    assert watch.refusal is None
    assert watch.next_step(status("MANUAL", False)) is EngageStep.SET_GUIDED
    watch.observe(status("GUIDED", False))
    assert watch.next_step(status("GUIDED", False)) is EngageStep.ARM


def test_once_the_start_up_has_settled_a_switch_out_of_guided_is_the_pilot_s() -> None:
    watch = run(status("INITIALISING", False), *[status("MANUAL", False) for _ in range(3)],
                status("GUIDED", False), status("HOLD", False))
    with pytest.raises(EngageRefusedError, match="left GUIDED for HOLD"):
        watch.next_step(status("HOLD", False))


def test_an_attempt_begun_just_after_initialising_still_waits_for_the_mode_to_settle() -> None:
    watch = EngagementWatch()
    watch.begin([status("INITIALISING", False), status("MANUAL", False)])
    assert watch.next_step(status("MANUAL", False)) is EngageStep.WAIT
    watch.observe(status("MANUAL", False))
    watch.observe(status("MANUAL", False))  # the third in a row
    assert watch.next_step(status("MANUAL", False)) is EngageStep.SET_GUIDED


def test_at_10_hz_heartbeats_the_start_up_settles_by_time_not_by_count() -> None:
    """Three 10 Hz heartbeats in MANUAL (0.2 s) are not the end of the start-up: the RC
    switch's reading overwrites a mode 0.4 s after it; 2 s of them are."""
    t0 = 1000.0
    watch = run(status("INITIALISING", False, t0), status("MANUAL", False, t0 + 0.1),
                status("MANUAL", False, t0 + 0.2), status("MANUAL", False, t0 + 0.3))
    assert watch.next_step(status("MANUAL", False, t0 + 0.3)) is EngageStep.WAIT
    watch.observe(status("GUIDED", False, t0 + 0.4))  # accepted, then overwritten:
    watch.observe(status("MANUAL", False, t0 + 0.8))  # the start-up's, not a pilot's
    assert watch.refusal is None
    for k in range(1, 21):
        watch.observe(status("MANUAL", False, t0 + 0.8 + 0.1 * k))
    assert watch.next_step(status("MANUAL", False, t0 + 2.8)) is EngageStep.SET_GUIDED


def test_an_attempt_takes_no_account_of_the_pilot_s_earlier_switches() -> None:
    watch = EngagementWatch()
    watch.begin([status("GUIDED", False), status("MANUAL", False), status("MANUAL", False)])
    assert watch.next_step(status("MANUAL", False)) is EngageStep.SET_GUIDED
