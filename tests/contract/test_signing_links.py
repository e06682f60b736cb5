"""Signing across the daemon's links: real MavlinkLink parsers fed real signed frames.

The replay window is per key, not per link (issue 10, finding 3), and a flood of
wrong-key frames cannot make the real sender's frames look like replays (finding 2).
"""

from __future__ import annotations

import time
from typing import Any

from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.replay import signing_timestamp
from pymavlink.dialects.v20 import ardupilotmega as mav

KEY = bytes(range(100, 132))  # a key no other test in this process uses
WRONG = bytes(range(1, 33))


def sender(key: bytes, sysid: int, compid: int, link_id: int, timestamp: int | None = None
           ) -> Any:
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.signing.secret_key = key
    m.signing.sign_outgoing = True
    m.signing.link_id = link_id
    m.signing.timestamp = signing_timestamp(time.time()) if timestamp is None else timestamp
    return m


def clear_all(m: Any) -> bytes:
    return bytes(mav.MAVLink_mission_clear_all_message(1, 191, 0).pack(m))


def heartbeat(m: Any) -> bytes:
    return bytes(mav.MAVLink_heartbeat_message(10, 3, 0, 0, 0, 3).pack(m))


def links() -> tuple[MavlinkLink, MavlinkLink, list[tuple[str, Any]]]:
    seen: list[tuple[str, Any]] = []
    autopilot = MavlinkLink("udpin:127.0.0.1:0", name="autopilot", signing_key=KEY)
    gcs = MavlinkLink("udpin:127.0.0.1:0", name="gcs", signing_key=KEY)
    for link in (autopilot, gcs):
        link.add_handler(lambda msg, lk: seen.append((lk.name, msg.get_type())))
    return autopilot, gcs, seen


def test_a_signed_command_captured_on_one_link_is_refused_when_replayed_on_the_other() -> None:
    autopilot, gcs, seen = links()
    frame = clear_all(sender(KEY, 255, 190, 5))
    assert gcs.feed(frame)
    assert not autopilot.feed(frame)
    assert not gcs.feed(frame)
    assert seen == [("gcs", "MISSION_CLEAR_ALL")]
    assert autopilot.counters["rejected_bad_signature"] == 1


def test_wrong_key_frames_with_the_largest_timestamp_do_not_lock_out_the_autopilot() -> None:
    autopilot, _, seen = links()
    for link_id in range(256):
        assert not autopilot.feed(heartbeat(sender(WRONG, 1, 1, link_id, 2**48 - 2)))
    assert autopilot.counters["rejected_bad_signature"] == 256
    real = sender(KEY, 1, 1, 0)
    for _ in range(3):
        assert autopilot.feed(heartbeat(real))
    assert seen == [("autopilot", "HEARTBEAT")] * 3
