"""SITL: a hold waypoint stops the true rover for its hold, a speed change sets a leg's speed.

The issue's finding was measured here: with ``hold_s: 5.0`` at x = 4 the rover
passed x = 4.07 at 0.80 m/s. Now the same kind of mission, uploaded with
``neurotrack upload`` from a YAML file, is judged on the simulator's ground truth:
the rover comes to rest at the hold waypoint, stays there at least the hold time,
then drives on; after a MAV_CMD_DO_CHANGE_SPEED in a QGC WPL file the next leg is
driven at that speed, not at the configured cruise speed.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT, Sitl, TruthRow

pytestmark = pytest.mark.sitl

HOLD_S = 5.0
AT_REST_MPS = 0.1  # the rover settles at the waypoint: a few cm/s of creep back and forth


def _upload(sitl: Sitl, path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "neurotrack", "upload", str(path), "--to",
                           f"udpout:127.0.0.1:{sitl.gcs_port}"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stdout + done.stderr


def _still_spans(truth: list[TruthRow], x: float, y: float, radius_m: float
                 ) -> list[tuple[float, float]]:
    """(start, end) [sim s] of each stretch the rover stood within ``radius_m`` of (x, y)."""
    spans: list[tuple[float, float]] = []
    start = None
    for row in truth:
        still = abs(row.v) < AT_REST_MPS and math.hypot(row.x - x, row.y - y) <= radius_m
        if still and start is None:
            start = row.t
        elif not still and start is not None:
            spans.append((start, row.t))
            start = None
    if start is not None:
        spans.append((start, truth[-1].t))
    return spans


def test_the_rover_stops_at_a_hold_waypoint_for_the_hold_then_drives_on(
        sitl: Sitl, tmp_path: Path) -> None:
    mission = tmp_path / "hold.yaml"
    mission.write_text("frame: local\nwaypoints:\n  - {x: 0.0, y: 0.0}\n"
                       f"  - {{x: 4.0, y: 0.0, hold_s: {HOLD_S}}}\n  - {{x: 4.0, y: 4.0}}\n")
    sitl.start_daemon("--auto-engage")
    sitl.start_sim(duration_s=45.0)
    sitl.wait_for(lambda: "event=ready" in sitl.daemon_text(), "daemon ready", proc=sitl.daemon)
    _upload(sitl, mission)
    truth = sitl.wait_sim()
    sitl.stop_daemon()
    spans = _still_spans(truth, 4.0, 0.0, 0.3)
    assert spans, "the rover never came to rest at the hold waypoint"
    longest = max(spans, key=lambda s: s[1] - s[0])
    assert longest[1] - longest[0] >= HOLD_S, spans
    # ... and it came to rest there, not past it (it passed x = 4.07 at 0.8 m/s before):
    before = [r for r in truth if r.t <= longest[1]]
    assert max(r.x for r in before) <= 4.15
    assert max(abs(r.v) for r in before if r.x >= 4.0) < 0.4  # braking, not 0.8 m/s
    after = [r for r in truth if r.t > longest[1]]
    assert min(math.hypot(r.x - 4.0, r.y - 4.0) for r in after) < 0.5  # then went on


def test_a_speed_change_sets_the_next_legs_speed(sitl: Sitl, tmp_path: Path) -> None:
    # NED: x north, y east. Leg to seq 1 (10 m east) at the configured 0.8 m/s, then
    # DO_CHANGE_SPEED 0.4 m/s, leg to seq 3 (10 m further east) at 0.4 m/s.
    mission = tmp_path / "speed.waypoints"
    mission.write_text(
        "QGC WPL 110\n"
        "0\t0\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
        "1\t0\t1\t16\t0\t0\t0\t0\t0\t10\t0\t1\n"
        "2\t0\t2\t178\t1\t0.4\t-1\t0\t0\t0\t0\t1\n"
        "3\t0\t1\t16\t0\t0\t0\t0\t0\t20\t0\t1\n")
    sitl.start_daemon("--auto-engage")
    sitl.start_sim(duration_s=60.0)
    sitl.wait_for(lambda: "event=ready" in sitl.daemon_text(), "daemon ready", proc=sitl.daemon)
    _upload(sitl, mission)
    truth = sitl.wait_sim()
    sitl.stop_daemon()
    first = [r.v for r in truth if 3.0 <= r.x <= 7.0 and abs(r.y) < 0.5]
    second = [r.v for r in truth if 13.0 <= r.x <= 17.0 and abs(r.y) < 0.5]
    assert first, "the rover did not drive the first leg"
    assert second, "the rover did not drive the second leg"
    assert sum(first) / len(first) == pytest.approx(0.8, abs=0.08)
    assert sum(second) / len(second) == pytest.approx(0.4, abs=0.04)
    assert max(r.x for r in truth) == pytest.approx(20.0, abs=0.3)
