"""A signed command captured before a daemon restart is refused when replayed after
it (issue 10, finding 3): the daemon persists its replay window in the state dir."""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

import pytest
from neurotrack.service.mavlink.replay import signing_timestamp
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.sitl.test_upload_roundtrip import EXAMPLES, DaemonRig

pytestmark = pytest.mark.sitl


def signed_clear_all(key: bytes) -> bytes:
    sender = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key = key
    sender.signing.sign_outgoing = True
    sender.signing.link_id = 9
    sender.signing.timestamp = signing_timestamp(time.time())
    return bytes(mav.MAVLink_mission_clear_all_message(1, 191, 0).pack(sender))


def send(port: int, frame: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(frame, ("127.0.0.1", port))


def test_a_signed_clear_replayed_after_a_restart_is_refused(tmp_path: Path) -> None:
    key_path = tmp_path / "signing.key"
    key = os.urandom(32)
    key_path.write_text(key.hex() + "\n")
    daemon = DaemonRig(tmp_path, signing_key=key_path)
    try:
        daemon.start()
        upload = ("upload", str(EXAMPLES / "square_local.yaml"), "--retries", "10")
        status, _, err = daemon.cli(*upload)  # retries: a loaded machine must not fail it
        assert status == 0, err
        # The original, sent until one is acted on: a clear from these ids at another
        # address is DENIED while an upload counts as in progress (a late re-sent COUNT
        # from the CLI on a loaded machine starts one), and then it is simply lost.
        for _ in range(20):
            captured = signed_clear_all(key)
            send(daemon.gcs_port, captured)
            deadline = time.monotonic() + 2.0
            while not daemon.stored().is_empty and time.monotonic() < deadline:
                time.sleep(0.05)
            if daemon.stored().is_empty:
                break
        assert daemon.stored().is_empty, daemon.logs()
        status, _, err = daemon.cli(*upload)
        assert status == 0, err
        daemon.stop()
        state = json.loads((daemon.state_dir / "signing.json").read_text())
        assert [9, 255, 190] in [entry[:3] for entry in state["streams"]]
        daemon.procs.clear()
        daemon.start()
        send(daemon.gcs_port, captured)  # the replay, seconds after the capture
        status, _, err = daemon.cli("mission", "download", "--retries", "10")
        assert status == 0, err  # a round trip after the replay
        assert not daemon.stored().is_empty, "the replayed clear was accepted"
    finally:
        daemon.stop()
