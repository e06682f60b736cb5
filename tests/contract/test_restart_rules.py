"""The whole daemon restarted under a rover that was left GUIDED and armed (in process).

The daemon and an ideal unicycle (the memory transport's fake rover, from
test_daemon_memory) run on one virtual-time loop. The rover is GUIDED and armed
before the daemon starts, as after a daemon restart mid-mission; the mission is
the stored one. Verdicts come from the rover's own trace (where it really went)
and from every command the daemon sent.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from neurotrack.service.control.engagement import ALREADY_ENGAGED, HELD
from neurotrack.service.control.safety import State
from neurotrack.service.mission.progress import mission_fingerprint

from neurotrack.geometry import Pose
from tests.contract.test_daemon_memory import Harness, _config, _mission, _run, running
from tests.small_missions import SMALL_MISSION_EDITS

pytestmark = pytest.mark.contract

LEGS = [(3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]  # ENU; the rover starts at the origin
MID_LEG = Pose(2.2, 1.2, math.pi / 2)  # stopped beside the second leg, facing north


def _closest(h: Harness, x: float, y: float) -> float:
    """How close the rover's true path came to (x, y) [m]."""
    return min(math.hypot(px - x, py - y) for _, px, py, _ in h.rover.trace)


async def _toggle_guided(h: Harness) -> None:
    """The operator selects HOLD, then GUIDED again."""
    h.rover.guided = False
    seen = h.rover.statuses
    await h.wait_for(lambda: h.rover.statuses >= seen + 2, 5.0)
    h.rover.guided = True


def _restarted(tmp_path: Path, on_start: str, name: str,
               progress_waypoint: int | None = None) -> tuple[object, str]:
    config = _config(tmp_path, name, **{"mission.on_start": on_start, **SMALL_MISSION_EDITS})
    mission = _mission(LEGS)
    from neurotrack.service.mission.store import MissionStore

    MissionStore(config.storage.mission_path).save(mission)
    if progress_waypoint is not None:
        (config.storage.state_dir / "progress.json").write_text(json.dumps({
            "format": "neurotrack-progress", "version": 1,
            "mission": mission_fingerprint(mission.waypoints_enu),
            "waypoint": progress_waypoint}))
    return config, name


@pytest.mark.parametrize("on_start", ["hold", "resume", "restart"])
def test_a_restarted_daemon_never_moves_a_rover_left_guided_and_armed(
        tmp_path: Path, on_start: str) -> None:
    config, name = _restarted(tmp_path, on_start, f"left-engaged-{on_start}", progress_waypoint=1)

    async def main() -> None:
        async with running(config, name, operator_engages=False, left_engaged=True,
                           start=MID_LEG) as h:  # type: ignore[arg-type]
            await h.wait_for(lambda: h.clock.now() > 8.0, 20.0)
            assert h.daemon.state is State.IDLE
            assert h.daemon.control.reason == ALREADY_ENGAGED
            assert h.rover.vehicle.commands, "zero setpoints are streamed"
            assert all(c.v == 0.0 and c.w == 0.0 for _, c in h.rover.vehicle.commands)
            assert math.hypot(h.rover.x - MID_LEG.x, h.rover.y - MID_LEG.y) == 0.0

    _run(main)


def test_on_start_hold_keeps_the_stored_mission_held_even_once_engaged(tmp_path: Path) -> None:
    config, name = _restarted(tmp_path, "hold", "restart-hold-engaged")

    async def main() -> None:
        async with running(config, name, operator_engages=False, left_engaged=True,
                           start=MID_LEG) as h:  # type: ignore[arg-type]
            await _toggle_guided(h)
            await h.wait_for(lambda: h.clock.now() > 10.0, 20.0)
            assert h.daemon.control.reason == HELD
            assert all(c.v == 0.0 and c.w == 0.0 for _, c in h.rover.vehicle.commands)

    _run(main)


def test_on_start_resume_rejoins_the_leg_it_was_on_at_its_nearest_point(tmp_path: Path) -> None:
    config, name = _restarted(tmp_path, "resume", "restart-resume", progress_waypoint=1)

    async def main() -> None:
        async with running(config, name, operator_engages=False, left_engaged=True,
                           start=MID_LEG) as h:  # type: ignore[arg-type]
            await _toggle_guided(h)
            await h.wait_for(lambda: h.daemon.state is State.HOLDING
                             and h.daemon.control.reason == "mission complete", 60.0)
            # It rejoined the leg (3,0)-(3,3) beside itself, near (3, 1.2), and went on to
            # (3, 3) and (0, 3); it never went back to the first waypoint.
            assert min(y for _, _, y, _ in h.rover.trace) > 1.0
            assert _closest(h, 3.0, 1.2) < 0.35
            assert _closest(h, *LEGS[1]) < 0.5
            assert _closest(h, *LEGS[2]) < 0.3

    _run(main)


@pytest.mark.parametrize(("on_start", "via_first"), [("restart", True), ("resume", False)])
def test_on_start_restart_drives_from_the_first_waypoint_and_resume_does_not(
        tmp_path: Path, on_start: str, via_first: bool) -> None:
    # The rover was on the last leg, (3,3)-(0,3), and has been carried back home.
    config, name = _restarted(tmp_path, on_start, f"home-{on_start}", progress_waypoint=2)

    async def main() -> None:
        async with running(config, name, operator_engages=False, left_engaged=True) as h:
            await _toggle_guided(h)
            await h.wait_for(lambda: h.daemon.state is State.HOLDING
                             and h.daemon.control.reason == "mission complete", 60.0)
            # Via the first waypoint: within 0.34-0.35 m of it (the stop's lead eases
            # the corner); not via it: 2.45 m.
            assert (_closest(h, *LEGS[0]) < 0.5) is via_first
            assert _closest(h, *LEGS[2]) < 0.3

    _run(main)


def test_a_stored_mission_that_cannot_be_driven_says_why_and_never_complete(
        tmp_path: Path) -> None:
    name = "restart-undrivable"
    config = _config(tmp_path, name)
    from neurotrack.service.mission.store import MissionStore

    # From the rover at the origin facing east: out 5 m and straight back past itself.
    MissionStore(config.storage.mission_path).save(_mission([(5.0, 0.0), (0.0, 0.3)]))

    async def main() -> None:
        async with running(config, name) as h:
            await h.wait_for(lambda: h.daemon.state is State.HOLDING, 20.0)
            reason = h.daemon.control.reason or ""
            assert reason.startswith("mission not drivable: the path turns by 176.6 deg")
            assert h.daemon.last_record is not None
            assert h.daemon.last_record.severity == 3  # ERROR, not a NOTICE of completion
            await h.wait_for(lambda: h.clock.now() > 10.0, 20.0)
            assert h.daemon.control.reason == reason, "still the real reason, not 'complete'"
            assert all(c.v == 0.0 for _, c in h.rover.vehicle.commands)

    _run(main)
