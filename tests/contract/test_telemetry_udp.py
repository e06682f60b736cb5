"""Telemetry over a real udpin link: what a ground station on loopback receives."""

from __future__ import annotations

import asyncio
import os
import time
from typing import Any

import pytest
from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.telemetry import StatusSnapshot, Telemetry, snapshot_values
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

TRACKING = StatusSnapshot(
    state="tracking", cross_track_m=0.25, pos_error_m=0.5, rate_hz=49.5, missed_ticks=2,
    rejected_poses=3, waypoint_index=4, pose_age_s=0.02, progress=0.4, engaged=True,
)


async def test_telemetry_reaches_a_ground_station_over_udp_from_1_191() -> None:
    link = MavlinkLink("udpin:127.0.0.1:0", name="gcs")
    await link.open()
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{link.local_port}", source_system=255, source_component=190
    )
    try:
        gcs.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        deadline = time.monotonic() + 10.0
        while link.last_heard_s(255, 190) is None:  # udpin replies only to peers it has heard
            assert time.monotonic() < deadline, "the link never heard the ground station"
            await asyncio.sleep(0.005)
        Telemetry([link]).publish(TRACKING, now=1.0)
        got: dict[str, Any] = {}
        sent = {name for name, _ in snapshot_values(TRACKING)}  # (unknown ones are left out)
        while len(got) < len(sent) and time.monotonic() < deadline:
            msg = gcs.recv_msg()
            if msg is None:
                await asyncio.sleep(0.01)
            elif msg.get_type() == "NAMED_VALUE_FLOAT":
                got[msg.name] = msg
        assert set(got) == sent
        assert {(m.get_srcSystem(), m.get_srcComponent()) for m in got.values()} == {(1, 191)}
        assert got["NT_XTRACK"].value == pytest.approx(0.25)
    finally:
        gcs.close()
        await link.close()
