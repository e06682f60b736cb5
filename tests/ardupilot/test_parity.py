"""Issue 8 item 6: each behaviour where our simulator differed from ArduPilot, as one claim
run against both: ArduPilot's own Rover SITL and ``neurotrack sim``.

The peers and probes are those of ``parity.py`` (``python -m tests.ardupilot.parity``
prints the whole side-by-side table; docs/ARDUPILOT.md records it). Our simulator
runs with ``--mode-reset 1.3``, its ArduPilot-like start-up (off by default); every
other rule here is its default behaviour.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.link.ardupilot import GUIDED_TIMEOUT_TEXT

from . import actions as op
from .conftest import SPEEDUP
from .observer import MODE
from .parity import (
    Peer,
    _acks,
    _position,
    _ready_and_guided,
    _yaw,
    ardupilot_peer,
    setpoint,
    sim_peer,
    stream_setpoints,
)
from .procs import ArduPilotDist

pytestmark = pytest.mark.timeout(300)

LPN = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
REBOOT = mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
SIM_ARGS = ("--mode-reset", "1.3")  # ArduPilot SITL came up in MANUAL 1.3 s after boot


def _peer(kind: str, dist: ArduPilotDist, tmp_path: Path, *sim_args: str,
          ) -> contextlib.AbstractContextManager[Peer]:
    if kind == "ardupilot":
        return ardupilot_peer(dist, tmp_path, "rover", SPEEDUP)
    return sim_peer(tmp_path, SPEEDUP, *sim_args)


@pytest.fixture(params=["ardupilot", "sim"])
def peer(request: pytest.FixtureRequest, ardupilot: ArduPilotDist,
         tmp_path: Path) -> Iterator[Peer]:
    with _peer(request.param, ardupilot, tmp_path, *SIM_ARGS) as made:
        yield made


@pytest.fixture(params=["ardupilot", "sim"])
def booting_peer(request: pytest.FixtureRequest, ardupilot: ArduPilotDist,
                 tmp_path: Path) -> Iterator[Peer]:
    """A peer whose start-up is still on when the observer connects: ArduPilot SITL
    starts its clock on that connection; our simulator at process start, so it gets
    a 10 s start-up (the same rule, long enough to be seen)."""
    with _peer(request.param, ardupilot, tmp_path, "--mode-reset", "10") as made:
        yield made


@pytest.fixture(params=["ardupilot", "sim"])
def car_peer(request: pytest.FixtureRequest, ardupilot: ArduPilotDist,
             tmp_path: Path) -> Iterator[Peer]:
    """ArduPilot's SITL car (``--model rover``), or our simulator as one (``--steering car``)."""
    with _peer(request.param, ardupilot, tmp_path, *SIM_ARGS, "--steering", "car") as made:
        yield made


def _first_ack(peer: Peer, command: int, after_wall_s: float) -> int:
    peer.obs.wait(lambda: bool(_acks(peer.obs, command, after_wall_s)),
                  f"COMMAND_ACK {command}", sim_s=5.0)
    return _acks(peer.obs, command, after_wall_s)[0]


def test_a_50_hz_stream_is_denied_with_ardupilots_text_and_40_hz_is_granted(peer: Peer) -> None:
    obs = peer.obs
    peer.wait_ready()
    obs.stream_ids = {}  # the observer's own interval requests would be ACKed too
    obs.wait_sim_s(1.0)
    wall = time.monotonic()
    obs.set_message_interval(LPN, 50.0)
    assert _first_ack(peer, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, wall) == (
        mavlink2.MAV_RESULT_DENIED)
    obs.wait(lambda: bool(obs.texts_matching("Requested rate for message ID 32 too fast. "
                                             "Increase SCHED_LOOP_RATE")),
             "the too-fast STATUSTEXT", sim_s=5.0)
    wall = time.monotonic()
    obs.set_message_interval(LPN, 40.0)
    assert _first_ack(peer, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, wall) == (
        mavlink2.MAV_RESULT_ACCEPTED)


def test_the_guided_timeout_stops_with_ardupilots_words_3_s_after_the_last_setpoint(
        peer: Peer) -> None:
    obs = peer.obs
    peer.wait_ready()
    op.set_mode_and_wait(obs, "GUIDED")
    op.arm_and_wait(obs)
    stream_setpoints(obs, 1.0, 0.3, 0.0)
    last = obs.t_s
    obs.wait(lambda: bool(obs.texts_matching("target not received")), "the timeout text",
             sim_s=10.0)
    text = obs.texts_matching("target not received")[0]
    assert text.text == GUIDED_TIMEOUT_TEXT
    assert 2.5 <= text.t_s - last <= 3.6


def test_gps_global_origin_comes_only_when_asked(peer: Peer) -> None:
    obs = peer.obs
    peer.wait_ready()  # it asked (REQUEST_MESSAGE) until the origin came
    ready = obs.t_s
    obs.wait_sim_s(6.0)
    assert obs.kept("GPS_GLOBAL_ORIGIN", after_s=ready + 1.0) == []


def test_start_up_reports_initialising_and_overwrites_an_early_guided(
        booting_peer: Peer) -> None:
    peer = booting_peer
    obs = peer.obs
    obs.wait(lambda: obs.last_heartbeat() is not None, "a heartbeat", sim_s=10.0)
    first = obs.last_heartbeat()
    assert first is not None
    assert first.custom_mode == MODE["INITIALISING"]
    wall = time.monotonic()
    obs.set_mode("GUIDED")
    assert _first_ack(peer, mavlink2.MAV_CMD_DO_SET_MODE, wall) == mavlink2.MAV_RESULT_ACCEPTED
    obs.wait(lambda: obs.mode_is("MANUAL"), "the end of start-up", sim_s=20.0)
    modes = [hb.custom_mode for hb in obs.heartbeats]
    assert MODE["GUIDED"] in modes
    assert modes[-1] == MODE["MANUAL"]
    assert modes.index(MODE["GUIDED"]) < len(modes) - 1 - modes[::-1].index(MODE["MANUAL"])


def test_reboot_is_refused_while_armed_and_restarts_the_vehicle_disarmed_in_manual(
        peer: Peer) -> None:
    obs = peer.obs
    peer.wait_ready()
    op.arm_and_wait(obs)
    wall = time.monotonic()
    obs.command(REBOOT, 1.0)
    assert _first_ack(peer, REBOOT, wall) == mavlink2.MAV_RESULT_FAILED
    obs.arm(False)
    obs.wait(lambda: obs.mode_is("MANUAL", armed=False), "disarmed", sim_s=10.0)
    boot = obs.boot
    wall = time.monotonic()
    obs.command(REBOOT, 1.0)
    assert _first_ack(peer, REBOOT, wall) == mavlink2.MAV_RESULT_ACCEPTED
    obs.wait(lambda: obs.boot != boot, "the boot clock restarting", sim_s=60.0)
    obs.wait(lambda: obs.mode_is("MANUAL", armed=False) and obs.last_heartbeat() is not None
             and obs.last_heartbeat().boot == obs.boot,  # type: ignore[union-attr]
             "MANUAL, disarmed, after the reboot", sim_s=30.0)


def test_setpoints_do_nothing_outside_guided(peer: Peer) -> None:
    obs = peer.obs
    peer.wait_ready()
    op.arm_and_wait(obs)  # armed, in MANUAL
    start = len(obs.fused)
    for _ in range(20):
        setpoint(obs, 0.8, 0.0)
        time.sleep(0.1 / obs.speedup)
    moved = [abs(r.vn_mps) + abs(r.ve_mps) for r in obs.fused[start:]]
    assert max(moved, default=0.0) < 0.05


def test_a_car_names_its_steering_servo_cannot_turn_in_place_and_coasts_after_a_zero_target(
        car_peer: Peer) -> None:
    obs = car_peer.obs
    car_peer.wait_ready()
    assert op.get_param(obs, "SERVO1_FUNCTION") == 26  # GroundSteering: a car
    assert op.get_param(obs, "SERVO3_FUNCTION") == 70
    _ready_and_guided(car_peer)
    x0, y0 = _position(obs)
    yaw0 = _yaw(obs)
    stream_setpoints(obs, 4.0, 0.0, 0.5)  # vx 0, 0.5 rad/s: a skid would turn 2 rad
    x1, y1 = _position(obs)
    assert abs(math.remainder(_yaw(obs) - yaw0, math.tau)) < 0.05
    assert math.hypot(x1 - x0, y1 - y0) < 0.05
    stream_setpoints(obs, 4.0, 0.8, 0.0)
    stream_setpoints(obs, 1.0, 0.0, 0.0)  # braked under ATC_STOP_SPEED, the throttle is cut
    x2, y2 = _position(obs)
    stream_setpoints(obs, 4.0, 0.0, 0.0)
    x3, y3 = _position(obs)
    # ArduPilot's car rolled 0.13 m on in the 2 s after the first; a skid, or our
    # simulator before the rule, stands still within its lag.
    assert math.hypot(x3 - x2, y3 - y2) >= 0.03
