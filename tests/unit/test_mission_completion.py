"""Mission completion is physical (issue 8 item 3), on a fake clock.

Seen on the real ArduPilot Rover with sparse poses: ``idle -> tracking``, ``tracking ->
stopping (pose stale or rejected)``, ``holding -> tracking (pose fresh again)``,
``tracking -> stopping (mission complete)`` within 1 s, and the rover never moved: the
restart projected the rover, standing at the start of a square that ends where it
starts, onto the end. Here the control loop (as the daemon builds it, paths built
between ticks) drives an ideal unicycle that, like that rover, starts moving a few
seconds after it is engaged; poses reach the loop at 1 or 4 Hz, a few mm off the
truth (EKF noise at rest), with drops. Whatever the pose rate, a mission completes
only when the rover, as seen in its pose, is within the arrival tolerance of the
last waypoint, having passed every waypoint in order; and the progress reported
never runs ahead of the distance the rover has driven.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.control.scheduler import RateScheduler
from neurotrack.service.control.tick import ControlLoop, TickRecord
from neurotrack.service.daemon import build_control
from neurotrack.service.transports.base import PoseSample, VehicleStatus

from neurotrack.geometry import Pose
from neurotrack.link.clock import FakeClock

RATE_HZ = 50.0
DT = 1.0 / RATE_HZ
# (0,4) <---- (4,4)     driven counter-clockwise from the rover at (0,0), facing east;
#   |           ^       it ends where it starts. As ArduPilot's tools write a mission,
#   v           |       home comes first: the rover, a few mm off home, is then a few mm
# (0,0) ----> (4,0)     from both the first and the last waypoint.
SQUARE = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0), (0.0, 0.0)]
# A lawnmower's rows 1 m apart, from the rover at (0,0) facing east.
ROWS = [(6.0, 0.0), (6.0, 1.0), (0.0, 1.0)]
# Pose minus truth, in turn: EKF noise at rest. The second and third put a rover standing
# at home nearer the square's last leg (x = 0, northwards) than its first (y = 0).
JITTER_M = ((0.002, -0.001), (-0.003, 0.008), (0.001, 0.004))
# Staleness limits for a 1 Hz pose stream (what issue 8's measured rate will set), and a
# cruise speed that leaves the rover 0.5 m blind per pose (at the stock 0.8 m/s its
# error at the end of the square can exceed the arrival tolerance).
FOR_1_HZ = {"link.stream_rate_hz": 1.0, "safety.pose_timeout_s": 2.5,
            "path.cruise_speed_mps": 0.5}
FOR_4_HZ = {"link.stream_rate_hz": 4.0}  # the stock 0.3 s pose timeout: one lost pose stops
# A waypoint counts as passed within this distance: a skipped leg misses one by 2 m or
# more; how closely a rover tracks with a pose or four a second is not the point here.
PASSED_M = 0.75


@dataclass
class Drive:
    """The loop, a fake clock and an ideal unicycle, with poses at ``pose_hz``."""

    pose_hz: float
    overrides: dict[str, object] = field(default_factory=dict)
    dropouts: list[tuple[float, float]] = field(default_factory=list)  # no poses in [a, b)
    start_delay_s: float = 0.0  # the vehicle ignores commands until then (issue 8: 0.6-4.3 s)
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    trace: list[tuple[float, float, float]] = field(default_factory=list)  # (t, x, y) true
    driven_m: list[float] = field(default_factory=list)  # true distance driven, per tick
    records: list[TickRecord] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.control: ControlLoop = build_control(load_config(None, self.overrides),
                                                  defer_builds=True)
        self.clock = FakeClock(0.0)
        self.sched = RateScheduler(RATE_HZ, 0.0)
        # The operator selects GUIDED after the daemon is up (the engage rules).
        self.control.on_vehicle(VehicleStatus(False, True, "MANUAL", 0.0))
        self._next_pose_s = 0.0
        self._poses = 0

    def _feed(self, now: float) -> None:
        self.control.on_vehicle(VehicleStatus(True, True, "GUIDED", now))
        if now + 1e-9 < self._next_pose_s:
            return
        self._next_pose_s += 1.0 / self.pose_hz
        if any(a <= now < b for a, b in self.dropouts):
            return
        dx, dy = JITTER_M[self._poses % len(JITTER_M)]
        self._poses += 1
        self.control.on_pose(PoseSample(Pose(self.x + dx, self.y + dy, self.theta), now))

    def _build_between_ticks(self) -> None:
        request = self.control.claim_request()
        if request is not None:
            try:
                result = request.build()
            except ValueError as exc:  # pragma: no cover - the missions here are drivable
                self.control.install_path(request, exc, self.clock.now())
            else:
                self.control.install_path(request, result, self.clock.now())

    def run(self, waypoints: list[tuple[float, float]], duration_s: float,
            each_tick: Callable[[Drive], None] | None = None) -> None:
        """Drive the mission until it is finished or ``duration_s`` has passed.

        ``each_tick`` is called before every tick (to inject a fault).
        """
        self.control.set_mission(waypoints, 0)
        for _ in range(round(duration_s * RATE_HZ)):
            if each_tick is not None:
                each_tick(self)
            now = self.clock.now()
            self._feed(now)
            self._build_between_ticks()
            record = self.control.tick(self.sched.on_wake(now))
            self.records.append(record)
            self.trace.append((now, self.x, self.y))
            self.driven_m.append(self.driven_m[-1] if self.driven_m else 0.0)
            if now >= self.start_delay_s:
                self._move(record.command.v, record.command.w)
            self.clock.advance(DT)
            if record.state == "holding" and record.reason == "mission complete":
                return

    def _move(self, v: float, w: float) -> None:
        self.driven_m[-1] += abs(v) * DT
        self.x += v * math.cos(self.theta) * DT
        self.y += v * math.sin(self.theta) * DT
        self.theta = math.remainder(self.theta + w * DT, 2.0 * math.pi)

    def completed_at(self) -> TickRecord | None:
        """The tick whose decision was "mission complete" (None if none was)."""
        for record in self.records:
            if any(t.reason == "mission complete" for t in record.transitions):
                return record
        return None


def _assert_progress_is_driven(drive: Drive) -> None:
    """The progress reported never runs ahead of the distance driven (0.5 m slack)."""
    gov = drive.control.reference.governor
    assert gov is not None
    for record, driven in zip(drive.records, drive.driven_m, strict=True):
        if record.progress is not None and record.progress < 1.0:
            assert record.progress * gov.path.length_m <= driven + 0.5, (record, driven)


def _assert_completion_is_physical(drive: Drive, waypoints: list[tuple[float, float]]) -> None:
    _assert_progress_is_driven(drive)
    done = drive.completed_at()
    assert done is not None, f"the mission did not complete; last state {drive.records[-1]}"
    tol = drive.control.reference.path_limits.arrival_tolerance_m
    last_x, last_y = waypoints[-1]
    assert done.pose is not None
    assert math.hypot(done.pose.x - last_x, done.pose.y - last_y) <= tol, done.pose
    after = -1.0
    for wx, wy in waypoints:  # every waypoint passed, each after the one before, by the end
        t, dist = min(((t, math.hypot(x - wx, y - wy)) for t, x, y in drive.trace
                       if after < t <= done.t), key=lambda p: p[1])
        assert dist < PASSED_M, f"waypoint ({wx}, {wy}) missed by {dist:.2f} m after {after:.1f} s"
        after = t


def _reasons(drive: Drive) -> list[str]:
    return [t.reason for r in drive.records for t in r.transitions]


def test_at_1_hz_a_rover_at_the_start_of_a_closed_square_is_not_done() -> None:
    # The stock staleness limits: every second a fresh pose resumes and, 0.3 s later,
    # goes stale; the rover creeps. Before the fix the first resume "completed" it.
    drive = Drive(pose_hz=1.0)
    drive.run(SQUARE, duration_s=30.0)
    reasons = _reasons(drive)
    assert "pose fresh again" in reasons  # it did stop and resume, many times
    assert drive.completed_at() is None, reasons[:6]
    _assert_progress_is_driven(drive)
    assert drive.records[-1].progress is not None
    assert drive.records[-1].progress < 0.05


def test_at_1_hz_with_limits_for_1_hz_a_closed_square_completes_only_at_its_end() -> None:
    # A 3 s dropout right after the start, before the rover moves: a stop, and a
    # resume at the start.
    drive = Drive(pose_hz=1.0, overrides=FOR_1_HZ, dropouts=[(0.5, 3.5)], start_delay_s=5.0)
    drive.run(SQUARE, duration_s=120.0)
    assert "pose fresh again" in _reasons(drive)
    _assert_completion_is_physical(drive, SQUARE)


def test_at_4_hz_with_drops_a_closed_square_completes_only_at_its_end() -> None:
    # Drops long enough to stop the rover: at the start (before it moves), mid-way, and
    # on the last leg (where a restart once projected the rover back onto the start).
    drive = Drive(pose_hz=4.0, overrides=FOR_4_HZ, start_delay_s=2.0,
                  dropouts=[(0.3, 1.3), (14.0, 15.0), (44.0, 45.0)])
    drive.run(SQUARE, duration_s=150.0)
    assert _reasons(drive).count("pose fresh again") >= 2
    _assert_completion_is_physical(drive, SQUARE)


def test_a_hold_and_resume_beside_the_next_row_does_not_skip_the_turn() -> None:
    # Poses lost for 1 s half-way along the first row; while holding, the rover is
    # pushed 0.6 m towards the second row (nearer it than its own). It must come back
    # to its row, drive the turn (6,0) -> (6,1) and finish the second row.
    def push(d: Drive) -> None:
        if not d.dropouts and d.x >= 3.0:
            now = d.clock.now()
            d.dropouts.append((now, now + 1.0))
        if d.dropouts and d.records[-1].state == "holding" and d.y < 0.5:
            d.y += 0.6

    drive = Drive(pose_hz=10.0)
    drive.run(ROWS, duration_s=60.0, each_tick=push)
    assert drive.dropouts, "the rover never got half-way"
    assert max(y for _, _, y in drive.trace if _ < drive.dropouts[0][1] + 1.0) > 0.5
    assert "pose fresh again" in _reasons(drive)
    indices = [r.waypoint_index for r in drive.records if r.waypoint_index is not None]
    assert sorted(set(indices)) == [0, 1, 2]
    assert indices == sorted(indices), "the waypoint being driven to went back or jumped"
    _assert_completion_is_physical(drive, ROWS)


@pytest.mark.parametrize("pose_hz", [1.0, 4.0])
def test_a_rover_that_has_not_moved_never_completes_a_closed_square(pose_hz: float) -> None:
    # ArduPilot ignores setpoints until its EKF origin is set (~10 s on a real vehicle,
    # PROTOCOL_NOTES.md): the rover stands at home, within the arrival tolerance of the
    # last waypoint, while its poses come and go (3 s drops: stops and resumes).
    drive = Drive(pose_hz=pose_hz, overrides=FOR_1_HZ if pose_hz == 1.0 else FOR_4_HZ,
                  start_delay_s=60.0, dropouts=[(1.0 + 5.0 * k, 4.0 + 5.0 * k) for k in range(4)])
    drive.run(SQUARE, duration_s=20.0)
    assert _reasons(drive).count("pose fresh again") >= 3
    assert drive.completed_at() is None, _reasons(drive)
    _assert_progress_is_driven(drive)
