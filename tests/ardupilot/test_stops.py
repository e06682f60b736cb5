"""Issue 8 item 5: every way a run can be stopped, on the real autopilot.

The daemon runs with the stock config through a wiretap on SERIAL1 (what it sends
is recorded on the wire, stamped with ArduPilot's clock); the rover's motion and
modes come from ArduPilot's own reports on the observer's link. Each run drives
the 20 m square and is interrupted on its first (20 m, northbound) leg once the
rover has driven 5 m. The mission is an open L (30 m north, 10 m east): a square
ends where it starts, which the daemon can take for finished (issue 8 item 3),
and these tests are about the stops, not that.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from . import actions as op
from .conftest import SPEEDUP
from .flights import Rig, daemon_rig, max_speed_mps, wait_driven, wait_for_finish
from .judge import RateSample, max_abs_rate_of_change
from .missions import ELL, OCTAGON, Mission
from .observer import MODE
from .procs import ArduPilotDist, stock_config_with

pytestmark = pytest.mark.timeout(900)

MODEL = "rover"
DO_SET_MODE = 176
ARM_DISARM = 400
REBOOT = 246
FORCE_REBOOT_WHILE_ARMED = 20190226  # ArduPilot refuses to reboot when armed without it
STILL_MPS = 0.01  # standing still: over 2 s windows, finer than SIMSTATE's 1.1 cm steps
STOCK = stock_config_with({})  # the limits the daemon must keep, read from the stock file


def _stock_limit(section: str, key: str) -> float:
    import yaml

    value: float = yaml.safe_load(STOCK)[section][key]
    return value


def _engaged_mid_leg(rig: Rig, *, auto_engage: bool, mission: Mission = ELL) -> float:
    """Upload the mission, engage, drive 5 m; returns the engage time [boot s]."""
    rig.upload(mission)
    obs = rig.observer
    if auto_engage:
        obs.wait(lambda: obs.engaged_at("GUIDED") is not None, "auto-engage", sim_s=90.0)
        engaged = obs.engaged_at("GUIDED")
        assert engaged is not None
    else:
        engaged = rig.engage_as_operator()
    wait_driven(obs, 5.0, after_s=engaged)
    return engaged


def _journal(rig: Rig) -> str:
    return rig.daemon.log_text()[-3000:] if rig.daemon is not None else ""


@pytest.mark.parametrize("mode", ["HOLD", "MANUAL"])
def test_a_pilot_switch_mid_mission_stops_the_daemon_commanding_and_it_never_reselects_guided(
        ardupilot: ArduPilotDist, tmp_path: Path, mode: str) -> None:
    """With --auto-engage (the case that could fight the pilot): once the pilot's
    switch has reached the daemon (the heartbeat passed the wiretap), at most five
    more moving setpoints go out (0.1 s of 50 Hz ticks: the event reaches the tick
    through the receive task; 5 were measured at 5x), and for 30 s the daemon sends
    no mode or arm command."""
    with daemon_rig(ardupilot, tmp_path, model=MODEL, speedup=SPEEDUP, auto_engage=True) as rig:
        engaged = _engaged_mid_leg(rig, auto_engage=True)
        obs, tap = rig.observer, rig.tap
        assert tap is not None
        op.set_mode_and_wait(obs, mode)
        obs.wait_sim_s(30.0)
        seen = [hb.t_s for hb in tap.heartbeats
                if hb.t_s > engaged and hb.custom_mode == MODE[mode]]
        assert seen, "the daemon never received a heartbeat in the pilot's mode"
        switched = seen[0]
        moving = [sp for sp in tap.setpoints if sp.t_s >= switched
                  and (sp.vx != 0.0 or sp.yaw_rate != 0.0)]
        assert len(moving) <= 5, (f"{len(moving)} moving setpoints after the switch reached "
                                  f"the daemon (first at {moving[0].t_s:.2f} s)\n{_journal(rig)}")
        assert not [c for c in tap.commands if c.t_s >= switched and c.command in
                    (DO_SET_MODE, ARM_DISARM)], _journal(rig)
        assert not [hb for hb in obs.heartbeats if hb.t_s > switched
                    and hb.custom_mode == MODE["GUIDED"]], "back in GUIDED after the pilot left it"
        assert max_speed_mps(obs, obs.t_s - 10.0, obs.t_s, span_s=2.0) < STILL_MPS, (
            "the rover is still moving")


def test_a_daemon_frozen_for_5_s_is_stopped_by_ardupilot_and_resumes_within_its_limits(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    """SIGSTOP for 5 simulated seconds: ArduPilot's own 3 s timeout stops the rover;
    after SIGCONT the daemon starts again from zero, its setpoints and the rover's
    speed change no faster than limits.max_accel_mps2 (no lurch), and it finishes."""
    max_accel = _stock_limit("limits", "max_accel_mps2")
    with daemon_rig(ardupilot, tmp_path, model=MODEL, speedup=SPEEDUP) as rig:
        engaged = _engaged_mid_leg(rig, auto_engage=False)
        obs, tap, daemon = rig.observer, rig.tap, rig.daemon
        assert tap is not None
        assert daemon is not None
        frozen = obs.t_s
        daemon.signal(signal.SIGSTOP)
        try:
            obs.wait_sim_s(5.0)
        finally:
            daemon.signal(signal.SIGCONT)
        resumed = obs.t_s
        stops = [t for t in obs.texts_matching("target not received") if t.t_s > frozen]
        assert stops, "ArduPilot did not time the frozen daemon out"
        assert 2.5 <= stops[0].t_s - frozen <= 4.0, f"timed out {stops[0].t_s - frozen:.1f} s in"
        # stopping, not stopped: a car in ArduPilot's stop coasts for seconds (docs/ARDUPILOT.md)
        before = max_speed_mps(obs, frozen - 2.0, frozen, span_s=0.5)
        assert max_speed_mps(obs, resumed - 0.6, resumed, span_s=0.5) < 0.5 * before, (
            "ArduPilot was not stopping the rover by the end of the freeze")
        finished = wait_for_finish(obs, ELL.waypoints_enu, after_s=engaged, sim_s=300.0)
        after = [sp for sp in tap.setpoints if sp.t_s >= resumed]
        assert after, "no setpoint after SIGCONT"
        moving = [sp for sp in after if sp.vx != 0.0]
        assert moving, f"the daemon never moved the rover again\n{_journal(rig)}"
        assert abs(moving[0].vx) <= 0.1, f"first setpoint after the freeze: {moving[0]}"
        commanded = [RateSample(sp.sent_s, sp.vx) for sp in after]  # on the daemon's clock
        assert max_abs_rate_of_change(commanded, 0.25) <= 1.1 * max_accel, _journal(rig)
        speeds = [v for v in obs.speeds(obs.boot) if resumed <= v.t_s <= resumed + 10.0]
        assert max_abs_rate_of_change(speeds, 0.25) <= 1.25 * max_accel
        assert finished, f"the mission did not finish after the freeze\n{_journal(rig)}"


def test_sigterm_mid_mission_streams_zero_setpoints_and_the_rover_stands_still_within_2_s(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    """Stationary as ArduPilot itself counts it: slower than ATC_STOP_SPEED."""
    with daemon_rig(ardupilot, tmp_path, model=MODEL, speedup=SPEEDUP) as rig:
        _engaged_mid_leg(rig, auto_engage=False)
        obs, tap, daemon = rig.observer, rig.tap, rig.daemon
        assert tap is not None
        assert daemon is not None
        assert daemon.proc is not None
        stop_speed = op.get_param(obs, "ATC_STOP_SPEED")
        terminated = obs.t_s
        daemon.signal(signal.SIGTERM)
        status = daemon.proc.wait(timeout=30.0)
        obs.wait_sim_s(5.0)
        after = [sp for sp in tap.setpoints if sp.t_s >= terminated]
        assert status == 0, _journal(rig)
        assert after, "no setpoint after SIGTERM"
        assert after[-1].vx == 0.0, f"the last setpoint moves: {after[-1]}"
        assert after[-1].yaw_rate == 0.0, f"the last setpoint turns: {after[-1]}"
        speed = max_speed_mps(obs, terminated + 2.0, obs.t_s)
        assert speed < stop_speed, (
            f"{speed:.3f} m/s from 2 s after SIGTERM (ATC_STOP_SPEED {stop_speed:g})")


def _reboot_mid_mission(rig: Rig, *, auto_engage: bool, mission: Mission = ELL) -> int:
    """Engaged mid-leg, then ArduPilot reboots (forced while armed); returns the
    observer's boot count after the reboot."""
    obs = rig.observer
    _engaged_mid_leg(rig, auto_engage=auto_engage, mission=mission)
    boot = obs.boot
    obs.command(REBOOT, 1.0, 0.0, 0.0, 0.0, 0.0, FORCE_REBOOT_WHILE_ARMED)
    obs.wait(lambda: obs.boot != boot, "ArduPilot rebooting", sim_s=60.0)
    return obs.boot


def test_after_an_autopilot_reboot_mid_mission_the_daemon_never_engages_without_auto_engage(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    """The operator engaged; after the reboot the vehicle is disarmed in MANUAL and
    stays so: the daemon sends no mode or arm command and the rover does not move."""
    with daemon_rig(ardupilot, tmp_path, model=MODEL, speedup=SPEEDUP) as rig:
        obs, tap = rig.observer, rig.tap
        assert tap is not None
        boot = _reboot_mid_mission(rig, auto_engage=False)
        op.wait_ready(obs)
        obs.wait_sim_s(30.0)
        assert not [c for c in tap.commands if c.command in (DO_SET_MODE, ARM_DISARM)]
        beats = [hb for hb in obs.heartbeats if hb.boot == boot]
        assert beats
        assert all(not hb.armed for hb in beats)
        assert max_speed_mps(obs, beats[0].t_s + 5.0, obs.t_s, span_s=2.0) < STILL_MPS
        assert tap.upstream_connects >= 2, "the line never came back after the reboot"


def test_after_an_autopilot_reboot_mid_mission_auto_engage_re_engages_and_finishes(
        ardupilot: ArduPilotDist, tmp_path: Path) -> None:
    """With --auto-engage a reboot is one of the engage triggers: once ArduPilot is
    up again the daemon engages (through INITIALISING -> MANUAL, which is ArduPilot
    starting, not a pilot) and drives the mission to its end.

    The mission is the lat/lon one. (ArduPilot's SITL restarts its physics at
    ``--home`` when it reboots: the rover jumps back home and the EKF origin comes
    back unchanged, so this cannot show an origin moving. A real rover's origin is
    set where it stands, and our simulator's reboot does that: the SITL tier's
    test_autopilot_reboot_stops_then_auto_engage_resumes_and_finishes, the transport's
    contract tests and tests/unit/test_mission_server.py hold the daemon to it.)"""
    with daemon_rig(ardupilot, tmp_path, model=MODEL, speedup=SPEEDUP, auto_engage=True) as rig:
        obs = rig.observer
        boot = _reboot_mid_mission(rig, auto_engage=True, mission=OCTAGON)
        obs.wait(lambda: any(hb.boot == boot and hb.armed and hb.custom_mode == MODE["GUIDED"]
                             for hb in obs.heartbeats), "re-engaged after the reboot", sim_s=120.0)
        engaged = next(hb.t_s for hb in obs.heartbeats
                       if hb.boot == boot and hb.armed and hb.custom_mode == MODE["GUIDED"])
        assert wait_for_finish(obs, OCTAGON.waypoints_enu, after_s=engaged, sim_s=300.0), (
            _journal(rig))
