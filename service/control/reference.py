"""The reference step of a tick: the mission, its path, and where on it the rover is.

:class:`MissionReference` owns the mission's waypoints, the path built from the
rover through the waypoints still ahead, and the
:class:`~neurotrack.governor.ReferenceGovernor` that moves the reference along it
(and projects the rover onto it). Each tracking tick :meth:`MissionReference.advance`
hands the tracker a desired state, with the rover's cross-track error and whether
the mission is done.

Building a path costs time that grows with the mission (milliseconds for a few
points, more for hundreds). With ``defer_builds`` no tick builds one: the step
files a :class:`PathRequest`, the owner of the loop (the daemon) takes it with
:meth:`~MissionReference.claim_request`, builds it elsewhere (a worker process) and
hands the result back between ticks (:meth:`~MissionReference.install`). A path
from rest is used only if the rover is still within ``START_OFFSET_M`` of the
pose it was built from, a takeover's within ``TAKEOVER_OFFSET_M`` (the rover
drove on meanwhile, v times the build time, along the path's first leg: the
reference starts at its projection); otherwise it is built again from the newest
pose.

A car (or a rover of unknown steering) whose first waypoint is more than 100 degrees
off its heading backs up first, with ``reverse_start``: :meth:`MissionReference.begin`
plans a :class:`~neurotrack.reverse_start.ReverseArc`, the ticks drive it (their
steps say ``reverse``), and when it has ended the path from rest is built from where
the rover stopped, rejoining the first leg at its nearest point (one corner, not the
forward loop's swing out ahead of the rover).
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

from neurotrack.geometry import DesiredState, Pose
from neurotrack.governor import ReferenceGovernor
from neurotrack.path_transfer import PathTables
from neurotrack.reverse_start import ReverseArc, plan_reverse_start
from neurotrack.waypoints import PathLimits, WaypointOptions, WaypointPath

_log = logging.getLogger(__name__)
SKID_START_TURN_RADIUS_M = 0.1  # a skid rover's start-up turn: nearly a turn in place
# A car's start-up turn: on ArduPilot's SITL car (square, first leg 90 deg right; its
# turning radius is about 0.9 m) with the stock k2 10 / k3 3, an S of 0.7 m oscillated
# (43 yaw-rate reversals, a waypoint missed by 0.62 m), 1.3 m gave 0.45 m cross-track
# RMS over the run, 1.0 m 0.34 m with 2 reversals and every waypoint within 0.04 m
# (bench_ardupilot --mission square_east, 2026-12-24 23:59 UTC; docs/ARDUPILOT.md).
CAR_START_TURN_RADIUS_M = 1.0
# Backing up at the start (reverse_start): the arc's radius, a fifth wider than the
# car's start turn so the corner onto the leg has room for its entry from rest; a
# walking pace; the path's acceleration.
REVERSE_RADIUS_M = 1.2 * CAR_START_TURN_RADIUS_M
REVERSE_SPEED_MPS = 0.4
START_OFFSET_M = 0.1  # a path built off the tick is used if the rover is this close to its start
_REST_MPS = 1e-6  # a reference speed at or under this is at rest
TAKEOVER_OFFSET_M = 2.0  # ... or this close for a takeover (moving on; the reference starts
#                          at the rover's projection, not behind it)


@dataclass(frozen=True, slots=True)
class PathRequest:
    """A waypoint path to build off the control tick (``defer_builds``).

    Immutable, picklable inputs only, so :meth:`build` may run in a worker process.

    Attributes:
        generation: which request this is (a newer one supersedes it).
        points: the path's points, the rover's position first [m, ENU].
        limits: how the points become a path.
        start_speed_mps: path speed at its start [m/s] (0 from rest, v for a takeover).
        start_heading_rad: path heading at its start (the rover's) [rad].
        start_pose: the rover's pose the request was made from.
        first_wp: mission index of the path's second point.
        options: per point, what it asks beyond its position (holds, acceptance
            radii, leg speeds); the rover's start point asks nothing.
        labels: per point, its name in errors ("item 3", as ground stations count).
        rejoin_point: ``points[1]`` is a point on a leg, standing in for mission
            index ``first_wp`` (-1: for the rover's own start, before the first
            waypoint); it asks for nothing.
    """

    generation: int
    points: tuple[tuple[float, float], ...]
    limits: PathLimits
    start_speed_mps: float
    start_heading_rad: float
    start_pose: Pose
    first_wp: int
    options: tuple[WaypointOptions, ...] | None = None
    labels: tuple[str, ...] | None = None
    rejoin_point: bool = False  # points[1] is a rejoin point (see MissionReference._submit)

    def build(self) -> WaypointPath:
        """Build the path (pure computation; raises ValueError for an undrivable one)."""
        return WaypointPath.build(self.points, self.limits, self.start_speed_mps,
                                  self.start_heading_rad, options=self.options,
                                  labels=self.labels)

    def build_tables(self) -> PathTables:
        """The path as arrays only (:mod:`neurotrack.path_transfer`): what a worker
        process hands back, cheap to pickle and to load (raises as :meth:`build`)."""
        return self.build().tables()


@dataclass(frozen=True, slots=True)
class ReferenceStep:
    """What the reference step hands on for one tick.

    Attributes:
        desired: the desired state for the tracker.
        cross_track_m: the rover's distance from the path, at its projection [m].
        done: the mission is complete (see :attr:`ReferenceGovernor.done`).
        slowing_mps: how much slower the reference will be ``ahead_s`` on (0 if it
            will not be slower) [m/s]; see :meth:`MissionReference.advance`.
        reverse: backing up: ``desired`` is the virtual forward rover's.
    """

    desired: DesiredState
    cross_track_m: float
    done: bool
    slowing_mps: float = 0.0
    reverse: bool = False

    @property
    def rest_ahead(self) -> bool:
        """The reference, moving now, will be at rest ``ahead_s`` on."""
        return self.desired.v + self.slowing_mps <= _REST_MPS < self.desired.v


class Install(enum.Enum):
    """What became of a path handed to :meth:`MissionReference.install`."""

    USED = "used"
    DROPPED = "dropped"  # superseded (new mission, left TRACKING) or no pose
    REQUESTED_AGAIN = "requested again"  # the rover moved too far: built again from its pose


@dataclass(frozen=True, slots=True)
class _ActivePath:
    governor: ReferenceGovernor
    first_wp: int  # mission index of the path's second point
    mission: int  # which mission it was built for (see MissionReference._mission)


@dataclass
class _Reversing:
    arc: ReverseArc
    leg_start: tuple[float, float]  # where the leg it rejoins begins: the rover's start
    t_s: float = 0.0  # time since it began [s]


class MissionReference:
    """The reference step (see the module docstring).

    Args:
        path_limits: how waypoints become a path.
        max_lead_m: the governor's lead limit [m].
        defer_builds: build paths off the tick (see above); False = at once.
        reverse_start: a car whose first waypoint is behind it backs up first (above).
    """

    def __init__(self, path_limits: PathLimits, max_lead_m: float,
                 defer_builds: bool = False, reverse_start: bool = False) -> None:
        self.path_limits = path_limits
        self.max_lead_m = max_lead_m
        self.defer_builds = defer_builds
        self.reverse_start = reverse_start
        self._reversing: _Reversing | None = None
        self._backed_up_from: tuple[float, float] | None = None  # its leg to rejoin, once
        self.waypoints: tuple[tuple[float, float], ...] = ()
        self.options: tuple[WaypointOptions, ...] | None = None  # one per waypoint
        self.seqs: tuple[int, ...] | None = None  # the mission seq of each waypoint
        self._mission = 0  # bumped by every set_mission
        self._start = 0  # mission index of the first waypoint still ahead, without a path
        self._active: _ActivePath | None = None
        self._generation = 0
        self._awaited: PathRequest | None = None  # the request whose path is awaited
        self._rejoin = False  # the next start from rest rejoins the current leg
        self._claimed = False
        self.path_builds = 0  # paths built (at once) or requested (deferred)
        self.path_errors = 0
        # "car", "skid" or None (unknown: planned as a car). The start-up turn onto
        # the first leg (a forward S back onto the leg) has SKID_START_TURN_RADIUS_M
        # for a skid rover, CAR_START_TURN_RADIUS_M otherwise.
        self.steering: str | None = None

    # ----------------------------------------------------------------- views

    @property
    def governor(self) -> ReferenceGovernor | None:
        """The governor of the path being driven (None without one)."""
        return None if self._active is None else self._active.governor

    @property
    def has_path(self) -> bool:
        """A path is being driven (possibly the previous mission's, during a takeover),
        or the rover is backing up before one."""
        return self._active is not None or self._reversing is not None

    @property
    def reversing(self) -> bool:
        """The rover is backing up before its path from rest (``reverse_start``)."""
        return self._reversing is not None

    @property
    def start_index(self) -> int:
        """Mission index of the first waypoint the latest path from rest drives to (past
        any the rover stood on; a rejoin point before it stands in for the one before)."""
        return self._start

    @property
    def backing_arc(self) -> ReverseArc | None:
        """The arc the rover is backing up along (None when it is not)."""
        return None if self._reversing is None else self._reversing.arc

    @property
    def awaiting_path(self) -> bool:
        """A path requested off the tick has not been installed yet."""
        return self._awaited is not None

    @property
    def progress(self) -> float | None:
        """Progress along the path being driven, 0..1 (None without one)."""
        return None if self._active is None else self._active.governor.progress

    @property
    def waypoint_index(self) -> int | None:
        """Mission index of the waypoint being driven to (None without a path)."""
        active = self._active
        if active is None:
            return None
        gov = active.governor
        # The path's points are the rover's start, then mission waypoints from first_wp
        # (-1 for a rejoin point on the leg from the rover's own start: still waypoint 0).
        return max(active.first_wp + min(gov.reached, len(gov.path.waypoint_s) - 1) - 1, 0)

    @property
    def reached_index(self) -> int | None:
        """Mission index of the last waypoint the rover has reached on this mission's path
        (the one before the path's first while it has reached none); None without a path."""
        active = self._current()
        if active is None:
            return None
        index = active.first_wp + active.governor.reached - 2
        return index if index >= 0 else None

    # ----------------------------------------------------------------- events

    def set_mission(self, waypoints_enu: Sequence[tuple[float, float]], start_index: int,
                    keep_driving: bool,
                    options: Sequence[WaypointOptions] | None = None,
                    seqs: Sequence[int] | None = None,
                    rejoin: bool = False) -> bool:
        """Load a mission (empty = cleared); returns True if it has a waypoint to drive to.

        Args:
            waypoints_enu: the mission's waypoints [m, ENU].
            start_index: the first one to drive to.
            keep_driving: the rover is tracking: keep driving the current path until the
                new one is ready (:meth:`take_over`), for a takeover without a jump.
            options: one per waypoint (holds, acceptance radii, leg speeds); None: none.
            seqs: the mission seq of each waypoint, to name them in errors ("item 3");
                None: they are named by their index.
            rejoin: the first start from rest rejoins the leg that ends at
                ``start_index`` at its nearest point to the rover (a resumed mission,
                ``mission.on_start: resume``), instead of heading straight for it.

        Raises:
            ValueError: ``options`` or ``seqs`` do not match the waypoints one for one.
        """
        for name, given in (("options", options), ("seqs", seqs)):
            if given is not None and len(given) != len(waypoints_enu):
                raise ValueError(f"{len(given)} waypoint {name} for {len(waypoints_enu)} "
                                 "waypoints")
        self._mission += 1
        self.options = None if options is None else tuple(options)
        self.seqs = None if seqs is None else tuple(seqs)
        self.waypoints = tuple((float(x), float(y)) for x, y in waypoints_enu)
        self._start = min(max(start_index, 0), len(self.waypoints))
        self._rejoin = rejoin
        self._reversing = self._backed_up_from = None
        has = self._start < len(self.waypoints)
        if not (has and keep_driving):
            self._active = None
        self._awaited = None  # a path for the previous mission is not wanted any more
        return has

    def begin(self, pose: Pose, resume: bool) -> ValueError | None:
        """Entering TRACKING: resume the path at the rover, or a new path from rest.

        Returns the error if a path built at once was not drivable (else None).
        """
        current = self._current()
        self._reversing = self._backed_up_from = None
        if resume and current is not None:
            current.governor.reset_from(pose)
            return None
        self._start = self._skip_reached(pose, self._first_ahead())
        arc = self._reverse_arc(pose)
        if arc is not None:
            _log.info("event=reverse_start turn_deg=%.0f length_m=%.2f radius_m=%.2f: the "
                      "first waypoint is behind a car; backing up, then rejoining its leg",
                      math.degrees(abs(arc.curvature) * arc.length_m), arc.length_m,
                      1.0 / abs(arc.curvature))
            self._reversing = _Reversing(arc, (pose.x, pose.y))
            self._rejoin = False  # it rejoins the leg from where it backed up from
            self._active = None
            self._awaited = None
            return None
        points, first_wp = self._from_rest(pose)
        failure = self._submit(pose, 0.0, points, first_wp,
                               rejoin_point=len(points) > len(self.waypoints) - self._start)
        if self.defer_builds:
            self._active = None  # from rest: zero until the new path is installed
        return failure

    def _reverse_arc(self, pose: Pose) -> ReverseArc | None:
        """The arc to back up along from rest, if the rover should (see the module)."""
        if not self.reverse_start or self.steering == "skid" or self._start >= len(
                self.waypoints):
            return None
        speed = min(REVERSE_SPEED_MPS, self.path_limits.cruise_speed_mps)
        return plan_reverse_start(pose, self.waypoints[self._start], REVERSE_RADIUS_M, speed,
                                  self.path_limits.max_accel_mps2)

    def _skip_reached(self, pose: Pose, start: int) -> int:
        """The first waypoint to drive to from rest: ``start``, past any the rover already
        stands on (within its acceptance radius, ``path.arrival_tolerance_m`` unless it
        asks for its own), while one remains after it and it asks for no hold.

        Missions start at home and the rover's pose at rest is a few mm off it: a leg
        to a point that close points anywhere, and its start-up turn would be a loop
        (issue 8 item 7). Such a waypoint is reached, not driven to.
        """
        while start < len(self.waypoints) - 1:
            option = None if self.options is None else self.options[start]
            if option is not None and option.hold_s > 0.0:
                break
            radius = (self.path_limits.arrival_tolerance_m
                      if option is None or option.accept_radius_m is None
                      else option.accept_radius_m)
            x, y = self.waypoints[start]
            if math.hypot(x - pose.x, y - pose.y) > radius:
                break
            _log.info("event=waypoint_skipped item=%d distance_m=%.3f: the rover is on it",
                      start if self.seqs is None else self.seqs[start],  # the mission seq
                      math.hypot(x - pose.x, y - pose.y))
            start += 1
        return start

    def _from_rest(self, pose: Pose) -> tuple[tuple[tuple[float, float], ...], int]:
        """The points of a path from rest (after the rover's position) and its first_wp.

        Normally the waypoints still ahead. Rejoining (once, for a resumed mission):
        the nearest point of the leg that ends at the first of them comes first, unless
        the rover is on that leg already or past its end.
        """
        ahead = self.waypoints[self._start:]
        rejoin, self._rejoin = self._rejoin, False
        if not rejoin or not ahead or self._start == 0:
            return ahead, self._start
        return self._onto_leg(pose, self.waypoints[self._start - 1])

    def _onto_leg(self, pose: Pose, leg_start: tuple[float, float]
                  ) -> tuple[tuple[tuple[float, float], ...], int]:
        """The waypoints still ahead, after the nearest point of the leg from
        ``leg_start`` to the first of them, unless the rover is on that leg already or
        past its end; and the path's first_wp (the rejoin point stands in for the leg's
        first waypoint, index start - 1: -1 for a leg from the rover's own start)."""
        ahead = self.waypoints[self._start:]
        near = nearest_on_segment((pose.x, pose.y), leg_start, ahead[0])
        tolerance = self.path_limits.arrival_tolerance_m
        if (math.hypot(near[0] - pose.x, near[1] - pose.y) <= tolerance
                or math.hypot(near[0] - ahead[0][0], near[1] - ahead[0][1]) <= tolerance):
            return ahead, self._start
        return (near, *ahead), self._start - 1

    def take_over(self, pose: Pose, speed_mps: float) -> ValueError | None:
        """While tracking: a path for this mission from the rover, at its speed, if none is
        being driven or built (a new mission arrived while tracking).

        Meanwhile the previous mission's path, if any, is driven on. Returns the error
        if a path built at once was not drivable (else None).
        """
        if (self._current() is not None or self._awaited is not None
                or self._reversing is not None):
            return None
        old, self._active = self._active, None
        speed = min(max(speed_mps, 0.0), self.path_limits.cruise_speed_mps)
        leg, self._backed_up_from = self._backed_up_from, None
        if leg is not None and old is None:  # after backing up: from rest, onto the leg
            points, first_wp = self._onto_leg(pose, leg)
            failure = self._submit(pose, 0.0, points, first_wp,
                                   rejoin_point=first_wp < self._start)
        else:
            failure = self._submit(pose, speed, self.waypoints[self._start:], self._start)
        if self.defer_builds:
            self._active = old  # keep driving the old path until the new one is ready
        return failure

    def drop_request(self) -> None:
        """Not tracking any more: a path being built is not wanted, nor backing up."""
        self._awaited = None
        self._reversing = self._backed_up_from = None

    # ----------------------------------------------------------------- the tick

    def advance(self, dt_s: float, pose: Pose, ahead_s: float = 0.0) -> ReferenceStep | None:
        """Move the reference on by ``dt_s`` [s] for the rover at ``pose`` (None: no path).

        ``ahead_s``: how far on [s] the step's ``slowing_mps`` looks (the vehicle's speed
        lag, so the command can lead a deceleration by it).

        Raises:
            ValueError: from the governor (a non-finite pose or dt).
        """
        if self._reversing is not None:
            return self._reverse_step(dt_s, pose, ahead_s)
        active = self._active
        if active is None:
            return None
        gov = active.governor
        desired = gov.advance(dt_s, pose)
        # The governor has just projected the rover onto the path near its last
        # projection (so a crossing leg cannot capture it): the distance to that
        # point is the cross-track error, without a second, whole-path search.
        on_x, on_y, _, _ = gov.path.geometry_at_s(gov.robot_s_m)
        cross = math.hypot(pose.x - on_x, pose.y - on_y)
        ahead = gov.speed_ahead_mps(ahead_s) if ahead_s > 0.0 else desired.v
        # (During a takeover the old mission's end is not this mission's.)
        return ReferenceStep(desired, cross, gov.done and active.mission == self._mission,
                             min(0.0, ahead - desired.v))

    def _reverse_step(self, dt_s: float, pose: Pose, ahead_s: float) -> ReferenceStep | None:
        """Backing up: the arc's desired state this tick; None once it has ended (the
        next tick's :meth:`take_over` files the path from rest)."""
        reversing = self._reversing
        assert reversing is not None
        if not (math.isfinite(dt_s) and dt_s > 0.0 and pose.is_finite()):
            raise ValueError(f"reference step needs dt > 0 and a finite pose, got {dt_s}, {pose}")
        if reversing.t_s >= reversing.arc.duration_s:
            self._reversing = None
            self._backed_up_from = reversing.leg_start
            _log.info("event=reverse_start_done x=%.2f y=%.2f", pose.x, pose.y)
            return None
        desired, _ = reversing.arc.desired_at(reversing.t_s)
        ahead, _ = reversing.arc.desired_at(reversing.t_s + ahead_s)
        reversing.t_s += dt_s
        # Off the arc: the lateral distance from the virtual rover's desired point.
        lateral = (-(pose.x - desired.x) * math.sin(desired.theta)
                   + (pose.y - desired.y) * math.cos(desired.theta))
        return ReferenceStep(desired, abs(lateral), False, min(0.0, ahead.v - desired.v),
                             reverse=True)

    # ----------------------------------------------------------------- building

    def claim_request(self) -> PathRequest | None:
        """The path request to build now, once (None if there is none or it is claimed)."""
        if self._awaited is None or self._claimed:
            return None
        self._claimed = True
        return self._awaited

    def install(self, request: PathRequest, result: WaypointPath | ValueError,
                pose: Pose | None, speed_mps: float) -> Install | ValueError:
        """Hand over a built path (or the ValueError building it raised), between ticks.

        Args:
            request: the request it was built from.
            result: the path, or the error.
            pose: the rover's newest pose.
            speed_mps: the speed commanded now [m/s] (for a takeover built again).

        Returns:
            What became of it, or the error if the mission is not drivable.
        """
        if request is not self._awaited:
            return Install.DROPPED
        self._awaited = None
        if isinstance(result, ValueError):
            return self._reject(result)
        if pose is None:
            return Install.DROPPED
        start = request.start_pose
        moving = request.start_speed_mps > 0.0
        limit_m = TAKEOVER_OFFSET_M if moving else START_OFFSET_M
        if math.hypot(pose.x - start.x, pose.y - start.y) > limit_m:
            # Again from the newest pose, at the speed the rover has now.
            speed = min(max(speed_mps, 0.0), self.path_limits.cruise_speed_mps) if moving else 0.0
            self._submit(pose, speed, request.points[1:], request.first_wp,
                         rejoin_point=request.rejoin_point)
            return Install.REQUESTED_AGAIN
        self._use(request, result)
        if moving and self._active is not None:
            # The rover drove on while the path was built: start the reference at its
            # projection (at the path's own speed there), not a few cm behind it.
            self._active.governor.start_at(pose)
        return Install.USED

    def _current(self) -> _ActivePath | None:
        """The path being driven if it is this mission's."""
        active = self._active
        return active if active is not None and active.mission == self._mission else None

    def _first_ahead(self) -> int:
        """Mission index of the first waypoint not yet reached."""
        if self._current() is None:
            return self._start
        index = self.waypoint_index
        return len(self.waypoints) if index is None else index

    def _submit(self, pose: Pose, start_speed_mps: float,
                points: Sequence[tuple[float, float]], first_wp: int,
                rejoin_point: bool = False) -> ValueError | None:
        """Build the path from ``pose`` through ``points`` now, or file the request.

        ``rejoin_point``: ``points[0]`` is a rejoin point standing in for waypoint
        ``first_wp`` (it asks for nothing: no hold, no radius of that waypoint's).
        """
        self._generation += 1
        options = labels = None
        if self.options is not None:
            skip = 1 if rejoin_point else 0
            ahead = self.options[first_wp + skip : first_wp + len(points)]
            options = (WaypointOptions(),) * (1 + skip) + ahead
        if self.seqs is not None:
            named = self.seqs[first_wp : first_wp + len(points)]
            if rejoin_point:  # it stands in for the leg's start, but is not that item
                named = self.seqs[first_wp + 1 : first_wp + len(points)]
                labels = ("the rover's position", "the rejoin point",
                          *(f"item {seq}" for seq in named))
            else:
                labels = ("the rover's position", *(f"item {seq}" for seq in named))
        limits = self.path_limits.for_steering(self.steering)
        if limits.start_turn_radius_m is None:
            # A car's S is never tighter than CAR_START_TURN_RADIUS_M unless its corners
            # are (the configured turn radius says what the car can drive).
            radius = (SKID_START_TURN_RADIUS_M if self.steering == "skid"
                      else min(CAR_START_TURN_RADIUS_M, limits.corner_radius_m))
            limits = dataclasses.replace(limits, start_turn_radius_m=radius)
        request = PathRequest(self._generation, ((pose.x, pose.y), *points), limits,
                              start_speed_mps, pose.theta, pose, first_wp, options, labels,
                              rejoin_point)
        self.path_builds += 1
        if self.defer_builds:
            self._awaited, self._claimed = request, False
            return None
        try:
            path = request.build()
        except ValueError as exc:
            return self._reject(exc)
        self._use(request, path)
        return None

    def _reject(self, exc: ValueError) -> ValueError:
        self.path_errors += 1
        _log.warning("event=path_rejected reason=%r", str(exc))
        self._active = None
        return exc

    def _use(self, request: PathRequest, path: WaypointPath) -> None:
        governor = ReferenceGovernor(path, self.max_lead_m)
        self._active = _ActivePath(governor, request.first_wp, self._mission)


def nearest_on_segment(point: tuple[float, float], a: tuple[float, float],
                       b: tuple[float, float]) -> tuple[float, float]:
    """The point of segment a-b nearest to ``point`` [m]."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    if length2 == 0.0:
        return a
    u = ((point[0] - a[0]) * dx + (point[1] - a[1]) * dy) / length2
    u = min(max(u, 0.0), 1.0)
    return a[0] + u * dx, a[1] + u * dy
