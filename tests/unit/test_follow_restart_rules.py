"""Following the autopilot's mission keeps the restart rules, with auto_engage too.

A daemon restarted under a rover left GUIDED and armed must not drive the first
mission it finds on the autopilot (the stored mission, by the restart rules), whatever
``mission.on_start`` says, until the operator engages again. The daemon is built but
not run: its mission server is made as at start-up, the follower's first find is
handed on as the follower hands it (``Followed(first=True)``), and the vehicle's
status is fed as the autopilot link would feed it.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from neurotrack.service.config import load_config
from neurotrack.service.control.engagement import ALREADY_ENGAGED, HELD
from neurotrack.service.daemon import Daemon
from neurotrack.service.mission.follower import Followed
from neurotrack.service.mission.model import build_mission
from neurotrack.service.mission.protocol import MissionItem
from neurotrack.service.transports.base import VehicleStatus

LOCAL = 1  # MAV_FRAME_LOCAL_NED: x north, y east


class StillClock:
    """The daemon's Clock at t = 0.5 s (the daemon is built, not run)."""

    speedup = 1.0

    def now(self) -> float:
        return 0.5

    async def sleep_until(self, t: float) -> None:
        raise AssertionError("the daemon is not run here")


@pytest.mark.parametrize("on_start", ["hold", "resume", "restart"])
def test_the_autopilots_mission_found_at_start_up_is_not_driven_on_a_rover_left_engaged(
        tmp_path: Path, on_start: str) -> None:
    config = load_config(None, {
        "link.url": "udpin:127.0.0.1:0", "link.gcs_url": None, "link.auto_engage": True,
        "mission.source": "autopilot", "mission.on_start": on_start,
        "storage.state_dir": str(tmp_path)})
    daemon = Daemon(config, StillClock())
    daemon._make_mission_server()  # as _open does at start-up
    left = VehicleStatus(guided=True, armed=True, mode_name="GUIDED", stamp_s=0.0)
    daemon.control.on_vehicle(left)  # the first status: GUIDED and armed already
    items = [MissionItem(0, LOCAL, 16, 0.0, 0.0), MissionItem(1, LOCAL, 16, 0.0, 5.0)]
    daemon._on_followed(Followed(build_mission(items, None, 1e4), None, first=True))
    daemon.control.on_vehicle(VehicleStatus(guided=True, armed=True, mode_name="GUIDED",
                                            stamp_s=0.5))
    reason = daemon.control.safety.disengaged_reason(0.5)  # type: ignore[attr-defined]
    assert reason in (ALREADY_ENGAGED, HELD), reason
