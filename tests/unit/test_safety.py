"""The safety state machine, arrow by arrow, on a fake clock (see safety.py's diagram)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import pytest
from neurotrack.service.control.engagement import Engagement
from neurotrack.service.control.limits import CommandLimiter
from neurotrack.service.control.reference import MissionReference
from neurotrack.service.control.safety import (
    PoseGate,
    SafetyMonitor,
    SafetyParams,
    Severity,
    State,
    StopReason,
)
from neurotrack.service.control.scheduler import RateScheduler
from neurotrack.service.control.tick import ControlLoop
from neurotrack.service.transports.base import PoseSample, VehicleStatus

from neurotrack.geometry import STOP, Command, DesiredState, Pose
from neurotrack.link.clock import FakeClock
from neurotrack.rover import RoverLimits
from neurotrack.waypoints import PathLimits

DT = 0.02
SPEED_UP = PathLimits().max_accel_mps2  # while tracking |v| grows at most this fast


def operator_engaging() -> Engagement:
    """Engage rules that saw the vehicle in MANUAL since start-up: the next GUIDED and
    armed status is the operator's engagement (these tests are about what follows it)."""
    rules = Engagement()
    rules.on_vehicle(VehicleStatus(False, True, "MANUAL", 0.0))
    return rules

PARAMS = SafetyParams(pose_timeout_s=0.3, max_pose_jump_m=1.0, max_speed_mps=1.0,
                      reanchor_after_s=3.0, vehicle_timeout_s=3.0, abort_distance_m=3.0)
DECEL_MPS2, YAW_DECEL_RAD_S2 = 1.0, 2.0  # the stop's ramp
# Limits loose enough that, while tracking, the limiter hands the tracker's command on
# unchanged: these tests are about the state machine and the stop, not the slew.
LOOSE = RoverLimits(10.0, 1e3, 10.0, 1e3)


class Rig:
    """The pose gate, the monitor and the limiter on a fake clock, fed as the daemon does."""

    def __init__(self) -> None:
        self.clock = FakeClock(100.0)
        self.poses = PoseGate(PARAMS)
        self.safety = SafetyMonitor(PARAMS, engagement=operator_engaging())
        self.limiter = CommandLimiter(LOOSE, DECEL_MPS2, YAW_DECEL_RAD_S2)

    def pose(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0) -> bool:
        return self.poses.accept(PoseSample(Pose(x, y, theta), self.clock.now())) is None

    def status(self, guided: bool = True, armed: bool = True, mode: str = "GUIDED") -> None:
        self.safety.on_vehicle(VehicleStatus(guided, armed, mode, self.clock.now()))

    def tick(self, tracker: Command | None = None) -> Command:
        latest = self.poses.latest
        self.safety.update(self.clock.now(), None if latest is None else latest.stamp_s,
                           self.poses.rejection, self.limiter.at_rest)
        cmd = self.limiter.limit(self.safety.state,
                                 tracker if self.safety.state is State.TRACKING else None, DT)
        self.clock.advance(DT)
        return cmd

    def tracking(self, v: float = 1.0, w: float = 0.5) -> None:
        """Engaged, with a mission and a fresh pose, moving at (v, w)."""
        self.status()
        self.pose()
        self.safety.on_mission(True)
        self.tick(Command(v, w))
        assert self.safety.state is State.TRACKING
        for _ in range(3):
            self.pose()
            self.status()
            self.tick(Command(v, w))


def test_idle_to_tracking_needs_engagement_a_mission_and_a_fresh_pose() -> None:
    rig = Rig()
    assert rig.tick() == STOP
    assert rig.safety.state is State.WAITING
    assert rig.safety.reason == "waiting for the vehicle's status"
    rig.status(guided=False, mode="MANUAL")
    rig.tick()
    assert rig.safety.reason == "vehicle in MANUAL, not GUIDED"
    rig.status(armed=False)
    rig.tick()
    assert rig.safety.reason == "vehicle disarmed"
    rig.status()
    rig.tick()
    assert rig.safety.state is State.IDLE
    assert rig.safety.reason == "no mission"
    rig.safety.on_mission(True)
    rig.tick()
    assert rig.safety.state is State.IDLE  # no pose yet
    rig.pose()
    cmd = rig.tick(Command(0.2, 0.0))
    assert rig.safety.state is State.TRACKING
    assert cmd == Command(0.2, 0.0)
    [*_, entered] = rig.safety.drain_transitions()
    assert (entered.old, entered.new, entered.resume) == (State.IDLE, State.TRACKING, False)


def test_stale_pose_decelerates_at_the_limit_then_holds_then_resumes_from_rest() -> None:
    rig = Rig()
    rig.tracking(v=1.0, w=0.5)
    lost_at = rig.clock.now()
    speeds = []
    for _ in range(200):
        rig.status()
        speeds.append((rig.clock.now(), rig.tick(Command(1.0, 0.5))))
        if rig.safety.state is State.HOLDING:
            break
    assert rig.safety.state is State.HOLDING
    assert rig.safety.stop_reason is StopReason.STALE_POSE
    # Full speed until the pose is stale, then down by decel * dt per tick.
    stopping = [(t, c) for t, c in speeds if t > lost_at + PARAMS.pose_timeout_s]
    for (_, a), (_, b) in itertools.pairwise(stopping):
        assert a.v - b.v <= DECEL_MPS2 * DT + 1e-12
        assert b.v <= a.v
    zero_at = next(t for t, c in speeds if c == STOP)
    assert zero_at - lost_at <= PARAMS.pose_timeout_s + 1.0 / DECEL_MPS2 + 2 * DT
    rig.pose()
    rig.status()
    rig.tick(Command(0.0, 0.0))
    assert rig.safety.state is State.TRACKING
    resumed = rig.safety.drain_transitions()[-1]
    assert resumed.resume is True
    assert resumed.old is State.HOLDING


@pytest.mark.parametrize("bad", [Pose(math.nan, 0.0, 0.0), Pose(0.0, math.inf, 0.0),
                                 Pose(0.0, 0.0, math.nan), Pose(5.0, 0.0, 0.0)],
                         ids=["nan", "inf", "nan-heading", "jump-5m"])
def test_implausible_poses_are_rejected_counted_and_treated_as_stale(bad: Pose) -> None:
    rig = Rig()
    rig.tracking()
    for _ in range(40):
        rig.status()
        assert rig.poses.accept(PoseSample(bad, rig.clock.now())) is not None
        rig.tick(Command(1.0, 0.0))
    assert rig.poses.rejected == 40
    assert rig.safety.state in (State.STOPPING, State.HOLDING)
    assert rig.safety.stop_reason is StopReason.STALE_POSE
    assert (rig.safety.reason or "").startswith("pose stale or rejected: ")  # and says why
    assert rig.poses.latest is not None
    assert rig.poses.latest.pose == Pose(0.0, 0.0, 0.0)


def test_a_refused_pose_followed_by_good_ones_is_not_blamed_for_a_later_stale_stop() -> None:
    rig = Rig()
    rig.tracking()
    assert not rig.pose(5.0, 0.0)  # a glitch
    assert "jumped" in (rig.poses.rejection or "")
    assert rig.pose()  # good poses again: the glitch is over
    assert rig.poses.rejection is None
    for _ in range(40):  # then the stream stops
        rig.status()
        rig.tick(Command(1.0, 0.0))
    assert rig.safety.stop_reason is StopReason.STALE_POSE
    assert rig.safety.reason == "pose stale or rejected"


def test_a_jump_within_the_motion_allowance_is_accepted() -> None:
    rig = Rig()
    assert rig.pose(0.0, 0.0)
    rig.clock.advance(0.5)
    assert rig.pose(1.4, 0.0)  # 1.0 m jump allowance + 1 m/s * 0.5 s
    rig.clock.advance(0.02)
    assert not rig.pose(3.0, 0.0)
    assert "jumped" in (rig.poses.rejection or "")


def test_out_of_order_poses_are_rejected() -> None:
    rig = Rig()
    rig.pose()
    assert rig.poses.accept(PoseSample(Pose(0, 0, 0), rig.clock.now() - 0.1)) is not None


def test_after_a_long_silence_a_far_pose_becomes_the_new_anchor() -> None:
    rig = Rig()
    rig.pose(0.0, 0.0)
    rig.clock.advance(PARAMS.reanchor_after_s + 0.1)
    assert rig.pose(20.0, 0.0)


def test_leaving_guided_stops_commanding_motion_at_once_and_goes_idle() -> None:
    rig = Rig()
    rig.tracking(v=1.0)
    rig.status(guided=False, mode="HOLD")
    rig.pose()
    assert rig.tick(Command(1.0, 0.0)) == STOP
    assert rig.safety.state is State.IDLE
    assert rig.safety.reason == "vehicle in HOLD, not GUIDED"
    rig.status()  # back in GUIDED: a new engagement, not an automatic resume of the stop
    rig.pose()
    rig.tick(Command(0.0, 0.0))
    assert rig.safety.state is State.TRACKING
    assert rig.safety.drain_transitions()[-1].resume is False


def test_disarming_while_stopping_drops_straight_to_idle() -> None:
    rig = Rig()
    rig.tracking()
    rig.safety.stop(StopReason.MISSION_DONE, rig.clock.now())
    rig.status(armed=False)
    assert rig.tick() == STOP
    assert rig.safety.state is State.IDLE


def test_a_silent_vehicle_means_waiting_with_zero_at_once_and_one_announcement() -> None:
    rig = Rig()
    rig.tracking()
    rig.clock.advance(PARAMS.vehicle_timeout_s + 0.1)
    rig.safety.drain_transitions()
    rig.pose()
    assert rig.tick(Command(1.0, 0.0)) == STOP
    assert rig.safety.state is State.WAITING
    assert rig.safety.reason == "waiting for the vehicle's status: none for 3 s"
    rig.safety.on_link("device absent")
    for _ in range(50):  # silent for another second: no new transition per tick
        rig.pose()
        assert rig.tick(Command(1.0, 0.0)) == STOP
    changes = rig.safety.drain_transitions()
    assert [(c.new, c.reason) for c in changes] == [
        (State.WAITING, "waiting for the vehicle's status: none for 3 s"),
        (State.WAITING, "waiting for the vehicle's status: none for 3 s (link: device absent)")]
    assert changes[0].severity is Severity.WARNING  # a vehicle that was heard is lost


def test_the_vehicle_heard_again_after_waiting_tracks_from_rest() -> None:
    rig = Rig()
    rig.tracking()
    rig.clock.advance(PARAMS.vehicle_timeout_s + 0.1)
    rig.tick()
    assert rig.safety.state is State.WAITING
    rig.safety.drain_transitions()
    rig.status()
    rig.pose()
    rig.tick(Command(0.1, 0.0))
    assert rig.safety.state is State.TRACKING
    [entered] = rig.safety.drain_transitions()
    assert (entered.old, entered.resume) == (State.WAITING, False)


def _drive_to_rest(rig: Rig) -> None:
    for _ in range(300):
        rig.pose()
        rig.status()
        rig.tick(Command(1.0, 0.0))
        if rig.safety.state is State.HOLDING:
            return


def test_mission_done_stops_and_holds_until_a_new_mission() -> None:
    rig = Rig()
    rig.tracking(v=0.3)
    rig.safety.mission_done(rig.clock.now())
    assert rig.safety.state is State.STOPPING
    _drive_to_rest(rig)
    assert rig.safety.state is State.HOLDING
    assert rig.safety.reason == "mission complete"
    for _ in range(20):  # fresh poses do not resume a finished mission
        rig.pose()
        rig.status()
        assert rig.tick(Command(1.0, 0.0)) == STOP
    assert rig.safety.state is State.HOLDING
    rig.safety.on_mission(True)
    rig.pose()
    rig.tick(Command(0.0, 0.0))
    assert rig.safety.state is State.TRACKING
    assert rig.safety.drain_transitions()[-1].resume is False


def test_cross_track_beyond_the_abort_distance_stops_and_reports() -> None:
    rig = Rig()
    rig.tracking()
    rig.safety.check_cross_track(2.9, rig.clock.now())
    assert rig.safety.state is State.TRACKING
    rig.safety.check_cross_track(3.2, rig.clock.now())
    assert rig.safety.state is State.STOPPING
    assert "3.20 m > 3 m" in (rig.safety.reason or "")
    _drive_to_rest(rig)
    assert rig.safety.state is State.HOLDING
    assert rig.safety.stop_reason is StopReason.CROSS_TRACK


def test_clearing_the_mission_while_tracking_stops_then_goes_idle() -> None:
    rig = Rig()
    rig.tracking()
    rig.safety.on_mission(False)
    rig.pose()
    rig.status()
    rig.tick()
    assert rig.safety.state is State.STOPPING
    assert rig.safety.reason == "mission cleared"
    for _ in range(200):
        rig.pose()
        rig.status()
        rig.tick()
        if rig.safety.state is State.IDLE:
            break
    assert rig.safety.state is State.IDLE
    states = [t.new for t in rig.safety.drain_transitions()]
    assert states[-3:] == [State.STOPPING, State.HOLDING, State.IDLE]


def test_bad_params_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="pose_timeout_s"):
        SafetyParams(pose_timeout_s=0.0)


# ------------------------------------------------------------- the final guard


@dataclass
class ScriptedTracker:
    """A Tracker (our protocol) that returns a fixed command: to test the guard."""

    command: Command
    name: str = "scripted"
    resets: int = 0

    def step(self, robot: Pose, desired: DesiredState, dt: float) -> Command:
        return self.command

    def reset(self) -> None:
        self.resets += 1


def _loop(tracker: ScriptedTracker, hold_after_s: float = 0.06) -> ControlLoop:
    loop = ControlLoop(poses=PoseGate(PARAMS),
                       safety=SafetyMonitor(PARAMS, engagement=operator_engaging()),
                       reference=MissionReference(PathLimits(cruise_speed_mps=0.8), max_lead_m=1.0),
                       tracker=tracker, limiter=CommandLimiter(RoverLimits(1.0, 1.0, 1.5, 3.0)),
                       hold_after_s=hold_after_s)
    loop.set_mission([(10.0, 0.0)], 0)
    return loop


def _control(command: Command) -> tuple[ControlLoop, FakeClock]:
    return _loop(ScriptedTracker(command)), FakeClock(100.0)


def _run(loop: ControlLoop, clock: FakeClock, ticks: int) -> list[Command]:
    sched = RateScheduler(50.0, clock.now())
    out = []
    for _ in range(ticks):
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        loop.on_pose(PoseSample(Pose(0.0, 0.0, 0.0), clock.now()))
        out.append(loop.tick(sched.on_wake(clock.now())).command)
        clock.advance(DT)
    return out


@pytest.mark.parametrize("bad", [Command(math.nan, 0.0), Command(0.0, math.inf)])
def test_a_non_finite_controller_output_never_leaves_the_service(bad: Command) -> None:
    loop, clock = _control(bad)
    for cmd in _run(loop, clock, 20):
        assert cmd == STOP
    assert loop.controller_faults == 20


def test_commands_are_clamped_to_the_limits_and_never_jump() -> None:
    loop, clock = _control(Command(50.0, -40.0))
    cmds = _run(loop, clock, 200)
    assert max(c.v for c in cmds) == pytest.approx(1.0)
    assert min(c.w for c in cmds) == pytest.approx(-1.5)
    for a, b in zip([STOP, *cmds], cmds, strict=False):
        assert abs(b.v - a.v) <= 1.0 * DT + 1e-12
        assert abs(b.w - a.w) <= 3.0 * DT + 1e-12


def test_while_tracking_the_command_speeds_up_at_the_path_s_rate_and_slows_at_the_rover_s(
        ) -> None:
    # Faster than the path accelerates is the tracker catching up: on ArduPilot's car
    # a command rising at up to 0.57 m/s^2 made a 0.75 m/s^2 start (0.67 kept to 0.5).
    # Braking keeps the rover's whole limit, forwards and in reverse.
    limiter = CommandLimiter(RoverLimits(1.0, 1.0, 1.5, 3.0))
    ups = [limiter.limit(State.TRACKING, Command(1.0, 0.0), DT, 0.5).v for _ in range(5)]
    assert ups == pytest.approx([0.5 * DT * k for k in range(1, 6)])
    assert limiter.limit(State.TRACKING, Command(0.0, 0.0), DT, 0.5).v == pytest.approx(
        ups[-1] - 1.0 * DT)
    limiter.rest()
    backs = [limiter.limit(State.TRACKING, Command(-1.0, 0.0), DT, 0.5).v for _ in range(3)]
    assert backs == pytest.approx([-0.5 * DT * k for k in range(1, 4)])
    assert limiter.limit(State.TRACKING, Command(0.0, 0.0), DT, 0.5).v == pytest.approx(
        backs[-1] + 1.0 * DT)


def test_the_daemon_never_commands_reverse_a_rover_ahead_of_its_reference_waits() -> None:
    # The paper's law asks for v < 0 when the rover is ahead of the reference (at the
    # end of a mission, by centimetres); every path is driven forwards, so the guard
    # sends 0 (slewed down to it) and keeps the yaw rate.
    loop, clock = _control(Command(0.5, 0.2))
    assert _run(loop, clock, 60)[-1] == Command(0.5, 0.2)
    tracker = loop.tracker
    assert isinstance(tracker, ScriptedTracker)
    tracker.command = Command(-0.3, 0.1)
    cmds = _run(loop, clock, 60)
    assert min(c.v for c in cmds) == 0.0
    assert cmds[-1] == Command(0.0, 0.1)
    for a, b in itertools.pairwise(cmds):
        assert a.v - b.v <= 1.0 * DT + 1e-12


def test_a_rover_facing_away_from_the_path_may_still_reverse_to_turn_back() -> None:
    # 107 degrees off after a wide corner: a car cannot turn on the spot, so the law's
    # reverse is how it gets its heading back (forward-only stood it still for good).
    loop, clock = _control(Command(0.5, 0.2))
    _run(loop, clock, 60)  # on the path, facing along it
    tracker = loop.tracker
    assert isinstance(tracker, ScriptedTracker)
    tracker.command = Command(-0.3, 0.5)
    sched = RateScheduler(50.0, clock.now())
    cmds = []
    for _ in range(60):
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        loop.on_pose(PoseSample(Pose(0.0, 0.0, math.radians(107.0)), clock.now()))
        cmds.append(loop.tick(sched.on_wake(clock.now())).command)
        clock.advance(DT)
    assert cmds[-1] == Command(-0.3, 0.5)


def test_a_pose_that_stops_updating_holds_the_last_command_instead_of_chasing_it() -> None:
    tracker = ScriptedTracker(Command(0.5, 0.2))
    clock = FakeClock(100.0)
    loop = _loop(tracker, hold_after_s=0.06)
    moving = _run(loop, clock, 60)[-1]
    assert moving == Command(0.5, 0.2)
    tracker.command = Command(1.0, 1.0)  # what it would do with the aging pose
    sched = RateScheduler(50.0, clock.now())
    held = []
    for _ in range(14):  # 0.28 s without a new pose: not yet stale (0.3 s)
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        held.append(loop.tick(sched.on_wake(clock.now())))
        clock.advance(DT)
    assert all(r.state == "tracking" for r in held)
    # Poses 20, 40, 60 ms old are still used (the command slews towards the new
    # output); from 80 ms on the last command is held, unchanged, until the stop.
    assert held[2].command != moving
    assert [r.command for r in held[3:]] == [held[2].command] * 11


def _lead_after(ticks: int = 120, gap_ticks: range = range(0), late_tick: int | None = None,
                late_s: float = 0.0) -> float:
    """The reference's lead over the rover [m] after driving the mission east for
    ``ticks`` periods at the scripted command (the rover moves as commanded): no pose in
    ``gap_ticks``; the loop ``late_s`` late for ``late_tick`` while poses kept coming."""
    loop, clock = _loop(ScriptedTracker(Command(0.5, 0.0))), FakeClock(100.0)
    sched = RateScheduler(50.0, clock.now())
    x, v = 0.0, 0.0
    record = None
    for i in range(ticks):
        if i == late_tick:
            clock.advance(late_s)
            x += v * late_s
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        if i not in gap_ticks:
            loop.on_pose(PoseSample(Pose(x, 0.0, 0.0), clock.now()))
        record = loop.tick(sched.on_wake(clock.now()))
        v = record.command.v
        x += v * DT
        clock.advance(DT)
    assert record is not None
    assert record.state == "tracking"
    assert record.ref is not None
    return record.ref.x - x


def test_a_pose_gap_does_not_leave_the_reference_behind_the_rover_that_drove_on() -> None:
    # 0.24 s without a pose (not yet stale): the last command is held and the rover
    # drives on, so the reference keeps the mission's time too. Frozen, it was 0.34 m
    # behind a skid at 2 m/s after a 0.2 s gap on ArduPilot's SITL, and the skid rang
    # through the next corner.
    assert _lead_after(gap_ticks=range(60, 72)) == pytest.approx(_lead_after(), abs=0.005)


def test_a_late_tick_moves_the_reference_on_by_the_whole_gap() -> None:
    # The loop itself ran 0.24 s late (under the pose timeout: not a stall) while the
    # rover drove the last command: the tracker integrates at most 0.1 s of it, the
    # reference moves on by all of it, as over 12 ticks on time.
    assert _lead_after(late_tick=60, late_s=12 * DT) == pytest.approx(_lead_after(ticks=132),
                                                                      abs=0.005)


# ------------------------------------------------------------- a stalled loop


def _tick_after(loop: ControlLoop, clock: FakeClock, sched: RateScheduler,
                gap_s: float) -> list[Command]:
    """The loop does not run for ``gap_s``; meanwhile status and poses keep arriving (the
    receive task reads the backlog first), so at the next tick all of it is fresh."""
    clock.advance(gap_s)
    out = []
    for _ in range(3):
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        loop.on_pose(PoseSample(Pose(0.0, 0.0, 0.0), clock.now()))
        out.append(loop.tick(sched.on_wake(clock.now())).command)
        clock.advance(DT)
    return out


def _moving_loop() -> tuple[ControlLoop, FakeClock, RateScheduler, ScriptedTracker]:
    tracker = ScriptedTracker(Command(0.5, 0.2))
    loop, clock = _loop(tracker), FakeClock(100.0)
    sched = RateScheduler(50.0, clock.now())
    for _ in range(60):
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        loop.on_pose(PoseSample(Pose(0.0, 0.0, 0.0), clock.now()))
        loop.tick(sched.on_wake(clock.now()))
        clock.advance(DT)
    assert loop.limiter.last == Command(0.5, 0.2)
    return loop, clock, sched, tracker


def test_after_a_5_s_freeze_the_first_tick_stops_at_rest_though_every_pose_is_fresh() -> None:
    # SIGSTOP for 5 s: the autopilot's own 3 s setpoint timeout stopped the rover, so the
    # last command (0.5 m/s) is not what the rover is doing; carrying on from it would
    # lurch a standing rover to cruise. The stop is over at once; the rover resumes
    # from rest, the tracker restarted.
    loop, clock, sched, tracker = _moving_loop()
    resets = tracker.resets
    first, second, third = _tick_after(loop, clock, sched, 5.0)
    assert first == STOP
    assert loop.safety.stop_reason is None  # resumed by the second tick
    # (Speeding up, at the path's 0.5 m/s^2, not the rover's 1.0.)
    assert (second.v, second.w) == (pytest.approx(SPEED_UP * DT), pytest.approx(3.0 * DT))
    assert third.v == pytest.approx(2 * SPEED_UP * DT)
    assert tracker.resets == resets + 1


def test_a_stall_shorter_than_the_autopilot_timeout_ramps_down_from_the_last_command() -> None:
    # 0.5 s: the autopilot was still driving the last command, so the stop ramps from
    # it at the stop deceleration (dt capped at 0.1 s), as a stale pose's stop does.
    loop, clock, sched, _ = _moving_loop()
    records = []
    clock.advance(0.5)
    loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
    loop.on_pose(PoseSample(Pose(0.0, 0.0, 0.0), clock.now()))
    records.append(loop.tick(sched.on_wake(clock.now())))
    assert records[0].state == "stopping"
    assert records[0].reason == "control loop stalled: no tick for 0.52 s"  # 0.5 s + a period
    assert records[0].severity == int(Severity.WARNING)
    assert records[0].command.v == pytest.approx(0.5 - 1.0 * 0.1)
    for _ in range(100):
        clock.advance(DT)
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        loop.on_pose(PoseSample(Pose(0.0, 0.0, 0.0), clock.now()))
        records.append(loop.tick(sched.on_wake(clock.now())))
        if records[-1].state == "tracking":
            break
    states = [r.state for r in records]
    assert states[-2:] == ["holding", "tracking"]
    assert records[-2].command == STOP
    assert records[-1].command.v == pytest.approx(SPEED_UP * DT)  # from rest
    for a, b in itertools.pairwise(r.command for r in records):
        assert a.v - b.v <= 1.0 * DT + 1e-12  # never a step down either


def test_a_gap_within_the_pose_timeout_is_not_a_stall() -> None:
    loop, clock, sched, _ = _moving_loop()
    commands = _tick_after(loop, clock, sched, 0.25)
    assert loop.safety.state is State.TRACKING
    assert commands == [Command(0.5, 0.2)] * 3


def test_a_stall_while_idle_changes_nothing() -> None:
    loop, clock = _loop(ScriptedTracker(Command(0.5, 0.2))), FakeClock(100.0)
    loop.set_mission([], 0)
    sched = RateScheduler(50.0, clock.now())
    assert _tick_after(loop, clock, sched, 0.0) == [STOP] * 3
    assert loop.safety.state is State.IDLE
    assert _tick_after(loop, clock, sched, 5.0) == [STOP] * 3
    assert (loop.safety.state, loop.safety.reason) == (State.IDLE, "no mission")


# ------------------------------------------------------------- the stop's lead


@dataclass
class FeedForward:
    """A Tracker that commands the reference's own speeds: the lead is all that differs."""

    name: str = "feed-forward"

    def step(self, robot: Pose, desired: DesiredState, dt: float) -> Command:
        return Command(desired.v, desired.w)

    def reset(self) -> None:
        pass


def _drive_on_the_reference(speed_lag_s: float) -> list[tuple[float, float]]:
    """A rover exactly on the reference along a 10 m line; (reference v, command v)."""
    loop = ControlLoop(poses=PoseGate(PARAMS),
                       safety=SafetyMonitor(PARAMS, engagement=operator_engaging()),
                       reference=MissionReference(PathLimits(cruise_speed_mps=0.8), max_lead_m=1.0),
                       tracker=FeedForward(),
                       limiter=CommandLimiter(RoverLimits(1.0, 1.0, 1.5, 3.0)),
                       speed_lag_s=speed_lag_s)
    loop.set_mission([(10.0, 0.0)], 0)
    clock = FakeClock(100.0)
    sched = RateScheduler(50.0, clock.now())
    pose, out = Pose(0.0, 0.0, 0.0), []
    for _ in range(2000):
        loop.on_vehicle(VehicleStatus(True, True, "GUIDED", clock.now()))
        loop.on_pose(PoseSample(pose, clock.now()))
        record = loop.tick(sched.on_wake(clock.now()))
        if record.ref is not None:
            out.append((record.ref.v, record.command.v))
            pose = record.ref.pose
        if record.mission_complete:
            break
        clock.advance(DT)
    return out


def test_a_stop_s_command_leads_the_reference_deceleration_by_the_speed_lag() -> None:
    # The reference's slowing over the next lag s on the way down (at -0.5 m/s^2 and
    # 0.3 s: 0.15 m/s below the reference), its own speed on the way up and at cruise.
    led = _drive_on_the_reference(0.3)
    plain = _drive_on_the_reference(0.0)
    assert all(cmd == pytest.approx(ref, abs=1e-9) for ref, cmd in plain)
    top = max(range(len(led)), key=lambda i: led[i][0])
    rising, falling = led[:top], led[top:]
    assert all(cmd == pytest.approx(ref, abs=1e-9) for ref, cmd in rising)
    # (The profile eases into its full -0.5 m/s^2 above ~0.6 m/s, leading by less there.)
    gaps = [ref - cmd for ref, cmd in falling if 0.3 < ref < 0.55]
    assert gaps
    assert min(gaps) == pytest.approx(0.15, abs=1e-6)
    assert max(gaps) == pytest.approx(0.15, abs=1e-6)
    assert max(ref - cmd for ref, cmd in falling) <= 0.15 + 1e-6
    assert min(cmd for _, cmd in led) >= 0.0  # led below zero at the very end: 0, never reverse


def test_a_stop_s_lead_slows_the_command_no_faster_than_the_path_decelerates() -> None:
    # The path's deceleration steps (0 to 0.14, then 0.5 m/s^2: its cells); v + lag * a
    # stepped the command down with it, at the limiter's 1 m/s^2, and ArduPilot's car
    # braked at 0.76 m/s^2. The lead is the reference's own slowing lag s on: its
    # command never slows faster than the path does (0.5 m/s^2).
    led = _drive_on_the_reference(0.5)
    slopes = [(b - a) / DT for (_, a), (_, b) in itertools.pairwise(led)]
    assert min(slopes) >= -0.5 - 1e-6
    assert min(slopes) < -0.45  # (it does decelerate)
    # The last 0.5 s (0.25 m/s down to rest at 0.5 m/s^2): 0, not the tracker's last
    # few cm/s, which ArduPilot's car braked through zero and rolled back from.
    top = max(range(len(led)), key=lambda i: led[i][0])
    last = [cmd for ref, cmd in led[top:] if 0.0 < ref < 0.24]
    assert last
    assert all(cmd == 0.0 for cmd in last)
