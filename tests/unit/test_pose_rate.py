"""The measured pose rate and the hold rule the control tick takes from it (fake time)."""

from __future__ import annotations

import pytest
from neurotrack.service.control.limits import CommandLimiter
from neurotrack.service.control.pose_rate import HoldRule, PoseRate
from neurotrack.service.control.reference import MissionReference
from neurotrack.service.control.safety import PoseGate, SafetyMonitor, SafetyParams
from neurotrack.service.control.tick import ControlLoop
from neurotrack.service.transports.base import PoseSample

from neurotrack.geometry import Pose
from neurotrack.rover import RoverLimits
from neurotrack.waypoints import PathLimits


def test_the_rate_is_poses_over_the_window_so_a_burst_does_not_read_as_fast() -> None:
    rate = PoseRate(window_s=2.0)
    t = 0.0
    for _ in range(40):  # 20 Hz on average, arriving in bursts of 4 every 0.2 s
        for k in range(4):
            rate.note(t + 0.001 * k)
        t += 0.2
    measured = rate.rate_hz()
    assert measured is not None
    assert 18.0 <= measured <= 23.0  # within one burst of 20 Hz; the gaps alone say 1000 Hz


def test_no_rate_until_the_window_holds_enough_poses() -> None:
    rate = PoseRate(window_s=1.0, min_samples=5)
    for k in range(4):
        rate.note(0.1 * k)
    assert rate.rate_hz() is None
    rate.note(0.4)
    assert rate.rate_hz() == pytest.approx(10.0)


def test_a_slower_stream_replaces_the_old_rate_within_one_window() -> None:
    rate = PoseRate(window_s=1.0)
    for k in range(50):
        rate.note(0.025 * k)  # 40 Hz
    start = 0.025 * 49
    for k in range(1, 12):
        rate.note(start + 0.1 * k)  # then 10 Hz
    assert rate.rate_hz() == pytest.approx(10.0, rel=0.1)


@pytest.mark.parametrize(("pose_hz", "expected_s"), [
    (50.0, 0.06),    # three 50 Hz ticks: a tick may fall between two poses
    (40.0, 0.0625),  # 2.5 periods at ArduPilot's fastest (40 Hz at SCHED_LOOP_RATE 50)
    (10.0, 0.15),    # 2.5 periods, and no more than half the pose timeout
    (1.0, 0.15),     # a 1 Hz stream holds at half the timeout, well before it is stale
])
def test_hold_after_follows_the_pose_period_within_its_bounds(pose_hz: float,
                                                               expected_s: float) -> None:
    rule = HoldRule(control_period_s=0.02, pose_timeout_s=0.3)
    assert rule.hold_after_s(1.0 / pose_hz) == pytest.approx(expected_s)


def test_the_tick_holds_after_two_and_a_half_measured_pose_periods() -> None:
    """Configured for 50 Hz poses, given 25 Hz (an autopilot that granted less): the
    loop holds the last command after 0.1 s without a pose, not after 0.06 s."""
    params = SafetyParams(pose_timeout_s=0.3)
    rule = HoldRule(control_period_s=0.02, pose_timeout_s=0.3)
    loop = ControlLoop(poses=PoseGate(params), safety=SafetyMonitor(params),
                       reference=MissionReference(PathLimits(cruise_speed_mps=0.8), 1.0),
                       tracker=_NoTracker(), limiter=CommandLimiter(RoverLimits()),
                       hold_after_s=rule.hold_after_s(1.0 / 50.0), hold_rule=rule)
    assert loop.hold_after_s == pytest.approx(0.06)
    for k in range(60):
        loop.on_pose(PoseSample(Pose(0.0, 0.0, 0.0), 0.04 * k))
    assert loop.pose_rate_hz == pytest.approx(25.0)
    assert loop.hold_after_s == pytest.approx(0.1)


class _NoTracker:
    name = "none"

    def step(self, robot: object, desired: object, dt: float) -> object:
        raise AssertionError("not used")

    def reset(self) -> None:
        pass
