"""The demo's telemetry watcher against a daemon-like peer on loopback UDP."""

from __future__ import annotations

import os
import time

import pytest
from neurotrack.sim.demo_procs import free_udp_port
from neurotrack.sim.demo_progress import TelemetryWatcher

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # MAVLINK20 must be set before this import


def test_free_udp_ports_are_bindable() -> None:
    import socket

    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))


def test_watcher_keeps_the_daemons_values_and_ignores_other_senders() -> None:
    port = free_udp_port()
    daemon = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                        source_component=191)
    watcher = TelemetryWatcher(f"udpout:127.0.0.1:{port}")
    watcher.open()
    # The autopilot (1, 1) is not the daemon (1, 191): its values must not count.
    stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{watcher.local_port}",
                                          source_system=1, source_component=1)
    try:
        stranger.mav.named_value_float_send(0, b"NT_FAKE", 1.0)
        stranger.mav.named_value_float_send(0, b"NT_XTRACK", 9.9)
        deadline = time.monotonic() + 20.0
        while daemon.recv_match(type="HEARTBEAT", blocking=False) is None:
            assert time.monotonic() < deadline, "no heartbeat from the watcher"
            watcher.poll()
            time.sleep(0.02)
        for name, value in [("NT_STATE", 1.0), ("NT_PROG", 0.4), ("NT_PROG", 1.0),
                            ("NT_STATE", 3.0), ("NT_XTRACK", 0.03)]:
            daemon.mav.named_value_float_send(0, name.encode(), value)
        daemon.mav.statustext_send(6, b"mission complete")
        while watcher.snapshot().get("NT_XTRACK") is None or not watcher.snapshot().texts:
            assert time.monotonic() < deadline, "telemetry never arrived"
            watcher.poll()
            time.sleep(0.02)
        tele = watcher.snapshot()
        assert tele.values["NT_PROG"] == pytest.approx(1.0)
        assert tele.values["NT_XTRACK"] == pytest.approx(0.03)
        assert "NT_FAKE" not in tele.values
        assert tele.seen_tracking
        assert tele.mission_done
        assert tele.texts == ("mission complete",)
        assert tele.state_name == "holding"
    finally:
        watcher.close()
        daemon.close()
        stranger.close()
