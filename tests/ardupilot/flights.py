"""Whole runs on ArduPilot SITL: the daemon driving a mission, or ArduPilot's own AUTO.

:func:`daemon_rig` brings up ArduPilot SITL (observer on SERIAL0, waited until
the EKF has its origin) and the real ``neurotrack run`` on SERIAL1, and always
stops both. :func:`fly_daemon` and :func:`fly_auto` fly a mission from upload to
the rover standing still at its end and return a :class:`Flight`, whose metrics
come from the observer's records only (:mod:`.judge`).
"""

from __future__ import annotations

import contextlib
import csv
import gc
import logging
import math
import re
import subprocess
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from neurotrack.service.control.safety import StopReason

from . import actions as op
from .judge import GeoPoint, RunMetrics, enu_from_geo, max_window_speed_mps, run_metrics, window
from .missions import Mission
from .observer import Observer
from .procs import ArduPilotDist, ArduRover, DaemonProcess
from .wiretap import Wiretap

_log = logging.getLogger(__name__)

FINISH_RADIUS_M = 1.5  # a waypoint counts as visited (for the finish wait) within this
STILL_S = 3.0  # standing still this long after the last waypoint ends a run [sim s]
STUCK_S = 60.0  # standing still this long short of the end: the run has failed [sim s]
JUDGE_HEARTBEAT_HZ = 10.0  # the judge times arming on 10 Hz heartbeats (ArduPilot grants it)


@dataclass
class Rig:
    """ArduPilot SITL, the observer on SERIAL0 and (optionally) the daemon on SERIAL1."""

    rover: ArduRover
    observer: Observer
    daemon: DaemonProcess | None
    workdir: Path
    tap: Wiretap | None = None  # between the daemon and SERIAL1

    @property
    def origin(self) -> GeoPoint:
        origin = self.observer.origin
        assert origin is not None, "no GPS_GLOBAL_ORIGIN heard"
        return origin

    def upload(self, mission: Mission) -> subprocess.CompletedProcess[str]:
        """``neurotrack upload`` of ``mission`` to the daemon; fails the run if refused."""
        assert self.daemon is not None
        path = mission.write_for_daemon(self.workdir / f"{mission.name}.waypoints", self.origin)
        done = self.daemon.upload(path)
        if done.returncode != 0:
            raise AssertionError(f"neurotrack upload failed ({done.returncode}):\n"
                                 f"{done.stdout}{done.stderr}\n{self.daemon.log_text()[-2000:]}")
        return done

    def engage_as_operator(self) -> float:
        """GUIDED, then arm, from the observer's link; returns the engage time [boot s]."""
        op.set_mode_and_wait(self.observer, "GUIDED")
        op.arm_and_wait(self.observer)
        engaged = self.observer.engaged_at("GUIDED")
        assert engaged is not None
        return engaged

    def alive(self) -> bool:
        return self.rover.alive()


# _NO_GC_PAUSES: the wiretap and the observer are threads of the test process, so
# its garbage collector's full passes stall the daemon's line. Late in a session
# (the module fixtures keep their flights) they took up to 58 ms (gc.callbacks over
# tests/ardupilot/test_missions.py, 2026-12-25 07:10 UTC): a 0.29 s gap at 5x,
# against the daemon's 0.3 s pose timeout, and the stale-pose stops that made CI fly
# three of its seven mission flights again. So a rig collects once before it starts
# and not while it runs (reference counting still frees all but cycles).


@contextlib.contextmanager
def daemon_rig(dist: ArduPilotDist, workdir: Path, *, model: str, speedup: float,
               edits: Mapping[str, object] | None = None, auto_engage: bool = False,
               with_daemon: bool = True, daemon_first: bool = False,
               daemon_dir: Path | None = None) -> Iterator[Rig]:
    """SITL up and ready, the daemon (if ``with_daemon``) started and linked, through
    a :class:`Wiretap` on SERIAL1; all stopped on exit, whatever happened.

    ``daemon_first``: the daemon is up (its line open) before ArduPilot's clock
    starts, so it sees the whole start-up (INITIALISING, arming refused); the rig
    is then handed over at once, not once ArduPilot is ready. ``daemon_dir``: the
    daemon's folder (its state: the stored mission), default ``workdir/daemon``.
    """
    rover = ArduRover(dist, workdir / "ardupilot", model=model, speedup=speedup)
    observer = Observer(0, speedup=speedup, heartbeat_hz=JUDGE_HEARTBEAT_HZ)
    daemon: DaemonProcess | None = None
    tap: Wiretap | None = None
    collecting = gc.isenabled()
    gc.collect()
    gc.disable()  # see _NO_GC_PAUSES
    try:
        rover.start()
        observer.port = rover.serial_port(0)
        if with_daemon:
            tap = Wiretap(rover.serial_port(1), clock=lambda: observer.t_s)
            tap.start()
            daemon = DaemonProcess(daemon_dir or workdir / "daemon", tap.url, speedup,
                                   auto_engage=auto_engage, edits=dict(edits or {}))
        if daemon is not None and tap is not None and daemon_first:
            daemon.start()
            daemon.wait_log(r"event=opening", "daemon start-up")
            deadline = time.monotonic() + 30.0
            while tap.connections == 0:  # its line is open before ArduPilot starts
                assert daemon.alive(), daemon.log_text()[-2000:]
                assert time.monotonic() < deadline, "the daemon never connected"
                time.sleep(0.01)
        observer.start()  # ArduPilot's clock starts with this connection to SERIAL0
        if not daemon_first:
            op.wait_ready(observer)
            if daemon is not None:
                daemon.start()
                daemon.wait_log(r"event=ready", "daemon linked to ArduPilot")
        yield Rig(rover, observer, daemon, workdir, tap)
    finally:
        if collecting:
            gc.enable()
        if daemon is not None:
            daemon.close()
        if tap is not None:
            tap.close()
        observer.close()
        rover.close()


@dataclass
class FinishWatch:
    """Fed true positions in order: have all waypoints been visited, and since when
    has the rover stood still?"""

    waypoints_enu: tuple[tuple[float, float], ...]
    radius_m: float = FINISH_RADIUS_M
    passed: int = 0
    moved_s: float = math.nan
    _anchor: tuple[float, float] = (math.nan, math.nan)

    def feed(self, t_s: float, x: float, y: float) -> None:
        if self.passed < len(self.waypoints_enu):
            wx, wy = self.waypoints_enu[self.passed]
            if math.hypot(x - wx, y - wy) <= self.radius_m:
                self.passed += 1
        if not math.hypot(x - self._anchor[0], y - self._anchor[1]) <= 0.02:
            self._anchor, self.moved_s = (x, y), t_s

    def finished(self, now_s: float, still_s: float) -> bool:
        return self.passed == len(self.waypoints_enu) and now_s - self.moved_s >= still_s

    def stuck(self, now_s: float, stuck_s: float) -> bool:
        return self.passed < len(self.waypoints_enu) and now_s - self.moved_s >= stuck_s


class _StuckError(Exception):
    pass


def wait_for_finish(obs: Observer, waypoints_enu: tuple[tuple[float, float], ...], *,
                    after_s: float, sim_s: float, still_s: float = STILL_S,
                    stuck_s: float = STUCK_S) -> bool:
    """Until the true track has visited every waypoint in order (within
    ``FINISH_RADIUS_M``) and then stood still for ``still_s``; False if not within
    ``sim_s``, or as soon as the rover has stood still for ``stuck_s`` short of the
    end (a run that has stopped short does not wait out its whole budget)."""
    origin = obs.origin
    assert origin is not None
    watch = FinishWatch(waypoints_enu)
    seen = [0]

    def finished() -> bool:
        rows = obs.truth[seen[0]:]
        seen[0] += len(rows)
        for row in rows:
            if row.t_s >= after_s:
                watch.feed(row.t_s, *enu_from_geo(origin, GeoPoint(row.lat_e7 * 1e-7,
                                                                    row.lon_e7 * 1e-7)))
        if watch.stuck(obs.t_s, stuck_s):
            raise _StuckError
        return watch.finished(obs.t_s, still_s)

    try:
        obs.wait(finished, "mission finished", sim_s=sim_s)
    except (AssertionError, _StuckError):
        return False
    return True


@dataclass
class Flight:
    """One flown mission, as ArduPilot reported it."""

    label: str
    model: str
    mission: Mission
    observer: Observer
    engage_s: float | None
    finished: bool
    boot: int = 0
    daemon_log: str = ""
    daemon_state_dir: Path | None = None
    wall_s: float = math.nan

    def metrics(self) -> RunMetrics | None:
        if self.engage_s is None:
            return None
        return run_metrics(self.observer.track(self.boot), self.observer.yaw_rates(self.boot),
                           self.observer.speeds(self.boot), self.mission.points_enu,
                           self.engage_s)


def mission_budget_s(mission: Mission, cruise_mps: float) -> float:
    """Simulated seconds a run may take: twice the cruise time plus a minute."""
    return 2.0 * mission.length_m / cruise_mps + 60.0


def fly_daemon(dist: ArduPilotDist, workdir: Path, *, model: str, speedup: float,
               mission: Mission, cruise_mps: float, edits: Mapping[str, object] | None = None,
               auto_engage: bool = False) -> Flight:
    """Upload ``mission`` to the daemon, engage (as the operator, or the daemon itself
    with ``auto_engage``) and record until the rover stands still at the end."""
    with daemon_rig(dist, workdir, model=model, speedup=speedup, edits=edits,
                    auto_engage=auto_engage) as rig:
        rig.upload(mission)
        obs = rig.observer
        if auto_engage:
            obs.wait(lambda: obs.engaged_at("GUIDED") is not None, "auto-engage", sim_s=90.0)
            engage_s = obs.engaged_at("GUIDED")
        else:
            engage_s = rig.engage_as_operator()
        assert engage_s is not None
        finished = wait_for_finish(obs, mission.waypoints_enu, after_s=engage_s,
                                   sim_s=mission_budget_s(mission, cruise_mps))
        assert rig.daemon is not None
        return Flight("neurotrack", model, mission, obs, engage_s, finished,
                      daemon_log=rig.daemon.log_text(), daemon_state_dir=rig.daemon.state_dir)


def fly_auto(dist: ArduPilotDist, workdir: Path, *, model: str, speedup: float,
             mission: Mission, cruise_mps: float) -> Flight:
    """The same mission in ArduPilot's own AUTO mode, WP_SPEED = ``cruise_mps``."""
    with daemon_rig(dist, workdir, model=model, speedup=speedup, with_daemon=False) as rig:
        obs = rig.observer
        op.set_param(obs, "WP_SPEED", cruise_mps)
        result = op.upload_mission(obs, mission.autopilot_items(rig.origin))
        assert result == 0, f"ArduPilot refused the mission: MISSION_ACK {result}"
        op.set_mode_and_wait(obs, "AUTO")
        op.arm_and_wait(obs)
        engage_s = obs.engaged_at("AUTO")
        assert engage_s is not None
        finished = wait_for_finish(obs, mission.waypoints_enu, after_s=engage_s,
                                   sim_s=mission_budget_s(mission, cruise_mps))
        return Flight("AUTO", model, mission, obs, engage_s, finished)


def achieved_speedup(obs: Observer) -> float:
    """ArduPilot's boot clock against real time over the recording (last boot only)."""
    beats = [hb for hb in list(obs.heartbeats) if hb.boot == obs.boot]
    if len(beats) < 2 or beats[-1].wall_s <= beats[0].wall_s:
        return math.nan
    return (beats[-1].t_s - beats[0].t_s) / (beats[-1].wall_s - beats[0].wall_s)


@dataclass(frozen=True)
class DaemonTiming:
    """How the daemon saw time while tracking (its run log and journal)."""

    pose_age_p50_s: float
    pose_age_p99_s: float
    pose_age_max_s: float
    tracking_ticks: int
    missed_ticks: int
    stale_stops: int


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def daemon_timing(state_dir: Path, journal: str) -> DaemonTiming | None:
    """Pose ages while tracking (run log), missed ticks and stale-pose stops (journal)."""
    runs = sorted((state_dir / "runs").glob("run-*.csv"))
    if not runs:
        return None
    with runs[-1].open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["state"] == "tracking" and r["pose_age_s"]]
    ages = [float(r["pose_age_s"]) for r in rows]
    missed = [int(m) for m in re.findall(r"event=overrun missed=\d+ total=(\d+)", journal)]
    stale = len(re.findall("new=stopping reason='" + re.escape(StopReason.STALE_POSE.value),
                           journal))
    return DaemonTiming(_percentile(ages, 0.5), _percentile(ages, 0.99),
                        max(ages, default=math.nan), len(rows), max(missed, default=0), stale)


def position_at(obs: Observer, t_s: float) -> tuple[float, float]:
    """The true position [m, ENU] at the first SIMSTATE at or after ``t_s``."""
    for s in obs.track(obs.boot):
        if s.t_s >= t_s:
            return s.x_m, s.y_m
    last = obs.track(obs.boot)[-1]
    return last.x_m, last.y_m


def wait_driven(obs: Observer, metres: float, *, after_s: float, sim_s: float = 60.0) -> None:
    """Until the true position is ``metres`` from where it was at ``after_s``."""
    x0, y0 = position_at(obs, after_s)

    def far() -> bool:
        x, y = position_at(obs, obs.t_s)
        return math.hypot(x - x0, y - y0) >= metres

    obs.wait(far, f"driven {metres:g} m", sim_s=sim_s)


def max_speed_mps(obs: Observer, start_s: float, end_s: float, span_s: float = 1.0) -> float:
    """The fastest the true track moved between two times, over ``span_s`` windows [m/s]."""
    return max_window_speed_mps(window(obs.track(obs.boot), start_s, end_s), span_s)


# The stops a mission flight never asks for, which only the machine can cause: at
# --speedup 5 a scheduling gap of 60 ms real is a 0.3 s pose gap or tick gap.
_MACHINE_STOPS = re.compile("new=stopping reason='(" + "|".join(
    re.escape(r.value) for r in (StopReason.STALE_POSE, StopReason.STALLED)) + ")")
KEPT_PACE = 0.8  # ArduPilot at less than this fraction of the speed-up: a slow machine
#: One line per flight flown again, and why: the session's summary prints them
#: (tests/conftest.py), so a second flight is never silent.
REFLOWN: list[str] = []


def disturbance(flight: Flight, speedup: float) -> str | None:
    """Why ``flight`` does not show the daemon at real time (the machine, not the
    daemon, fell behind the speed-up), or None if nothing says so: a stale-pose or
    stalled-loop stop in the daemon's journal (no mission flight injects either), or
    ArduPilot below ``KEPT_PACE`` of ``speedup``."""
    stops = _MACHINE_STOPS.findall(flight.daemon_log)
    if stops:
        return f"{len(stops)} stop(s) for {', '.join(sorted(set(stops)))}"
    achieved = achieved_speedup(flight.observer)
    if achieved < KEPT_PACE * speedup:
        return f"ArduPilot kept {achieved:.2f}x of {speedup:g}x"
    return None


def fly_daemon_undisturbed(dist: ArduPilotDist, workdir: Path, *, model: str, speedup: float,
                           mission: Mission, cruise_mps: float,
                           edits: Mapping[str, object] | None = None) -> Flight:
    """:func:`fly_daemon`, flown a second time (and then kept, whatever it shows) if
    the first was disturbed (:func:`disturbance`). The first flight's reason and
    metrics go to ``REFLOWN`` and the log, so a rerun is never silent: the test
    session's summary prints them.

    Why: a claim like "the stop within 0.3 m" is about the daemon at real time. At 5x
    a 60 ms hiccup of a loaded machine is a 0.3 s gap, which the daemon rightly
    meets with a stop and a restart from rest; that run says nothing about tracking.
    A daemon that causes such stops itself fails the second flight as well."""
    first = fly_daemon(dist, workdir / "first", model=model, speedup=speedup,
                       mission=mission, cruise_mps=cruise_mps, edits=edits)
    why = disturbance(first, speedup)
    if why is None:
        return first
    line = (f"{mission.name} on {model}, {workdir.name}: {why}; the first flight's"
            f" metrics: {first.metrics()}")
    REFLOWN.append(line)
    _log.warning("event=flight_reflown %s", line)
    return fly_daemon(dist, workdir / "second", model=model, speedup=speedup,
                      mission=mission, cruise_mps=cruise_mps, edits=edits)
