"""SITL: what a ground station connected to the daemon sees of a mission's progress.

A ground station (pymavlink, 255/190) on the daemon's GCS link uploads a mission
with a home item, a speed change and a hold, and listens while the daemon drives
it on the simulator: MISSION_CURRENT from 1/191 about once a second and on every
change, counting items as the ground station does; MISSION_ITEM_REACHED once per
waypoint, in order; NT_* values never NaN.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import pytest
from neurotrack.service.mission.client import UploadTransfer, run_transfer
from neurotrack.service.mission.protocol import MissionItem

from tests.small_missions import SMALL_MISSION_CONFIG

from .conftest import Sitl

pytestmark = pytest.mark.sitl

GLOBAL, LOCAL, MISSION_FRAME = 0, 1, 2
#  seq 0 home (never driven), 1 (4 m north), 2 DO_CHANGE_SPEED, 3 (4 m north, 4 m east,
#  hold 2 s), 4 (back east of the start): NED x north, y east
ITEMS = [
    MissionItem(0, GLOBAL, 16, -35.363262, 149.165237, 584.0),
    MissionItem(1, LOCAL, 16, 4.0, 0.0),
    MissionItem(2, MISSION_FRAME, 178, 0.0, 0.0, param1=1.0, param2=0.6, param3=-1.0),
    MissionItem(3, LOCAL, 16, 4.0, 4.0, param1=2.0),
    MissionItem(4, LOCAL, 16, 0.0, 4.0),
]
WAYPOINTS_ENU = {1: (0.0, 4.0), 3: (4.0, 4.0), 4: (4.0, 0.0)}  # seq -> (east, north)


def _listen(conn: Any, sitl: Sitl, seconds: float) -> list[tuple[float, Any]]:
    """(real time, message) from 1/191 until ``seconds`` have passed or the sim ends."""
    got: list[tuple[float, Any]] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and sitl.sim is not None and sitl.sim.poll() is None:
        msg = conn.recv_match(blocking=True, timeout=0.1)
        if msg is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191):
            got.append((time.monotonic(), msg))
    return got


def _listen_for(conn: Any, seconds: float) -> list[tuple[float, Any]]:
    """(real time, message) from 1/191 for ``seconds`` (the simulator may be gone)."""
    got: list[tuple[float, Any]] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.1)
        if msg is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191):
            got.append((time.monotonic(), msg))
    return got


def test_a_ground_station_sees_the_current_item_and_each_waypoint_reached(sitl: Sitl) -> None:
    from pymavlink import mavutil

    sitl.start_daemon("--auto-engage", config=SMALL_MISSION_CONFIG)
    sitl.start_sim(duration_s=60.0)
    sitl.wait_for(lambda: "event=ready" in sitl.daemon_text(), "daemon ready", proc=sitl.daemon)
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sitl.gcs_port}", source_system=255,
                                      source_component=190)
    try:
        upload = UploadTransfer(ITEMS, send=conn.mav.send, clock=time.monotonic)
        outcome = run_transfer(conn, upload)
        assert outcome.ok, outcome.reason
        heard = _listen(conn, sitl, seconds=60.0)
        truth = sitl.wait_sim()
        # The simulator has stopped: once the daemon has lost its vehicle (3 s on its
        # clock), MISSION_CURRENT says the vehicle's mode is unknown, not still GUIDED.
        lost = _listen_for(conn, 4.0 / sitl.speedup + 2.0)
    finally:
        conn.close()
    sitl.stop_daemon()

    reached = [m.seq for _, m in heard if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 3, 4], sitl.daemon_text()[-2000:]
    currents = [(t, m) for t, m in heard if m.get_type() == "MISSION_CURRENT"]
    seqs = [m.seq for _, m in currents]
    assert {m.total for _, m in currents} == {4}  # the last item's seq
    assert 0 not in seqs
    assert 2 not in seqs
    assert seqs == sorted(seqs)  # forward only
    assert currents[-1][1].mission_state == 5  # MISSION_STATE_COMPLETE
    # about once a second (real time: the daemon's clock runs --speedup times faster,
    # and MISSION_CURRENT follows it)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(currents)]
    assert max(gaps) < 2.0 / sitl.speedup + 0.5
    values = [m.value for _, m in heard if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert values
    assert all(math.isfinite(v) for v in values)
    texts = [m.text for _, m in heard if m.get_type() == "STATUSTEXT"]
    assert "neurotrack: reached item 3, holding 2 s" in texts
    after_loss = [m for _, m in lost if m.get_type() == "MISSION_CURRENT"]
    assert after_loss, sitl.daemon_text()[-2000:]
    assert after_loss[-1].mission_mode == 0  # MISSION_MODE_UNKNOWN
    assert after_loss[-1].mission_state == 5  # still COMPLETE: the mission, not the vehicle
    # ... and the true rover did pass each of them
    for seq, (x, y) in WAYPOINTS_ENU.items():
        assert min(math.hypot(r.x - x, r.y - y) for r in truth) < 0.5, seq
