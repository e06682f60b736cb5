"""The transport contract: one class of claims, run against every backend.

``TransportContract`` is the base (not collected itself: no ``Test`` prefix). A
backend's subclass overrides the ``pair`` fixture to yield an *unopened*
transport and a *not yet started* :class:`TransportPeer` (the vehicle side,
decoding the wire on its own, independently of the transport's code), and cleans
both up afterwards. The CAN backend subclasses it in its own file::

    from tests.contract.test_transport_contract import PeerCommand, TransportContract, TransportPeer

    class TestCanContract(TransportContract):
        @pytest.fixture
        async def pair(self): ...

This file runs it against the in-memory backend and against MAVLink (with
:class:`FakeAutopilot`, a pymavlink ``mavutil`` peer that behaves like ArduPilot
Rover in the ways PROTOCOL_NOTES.md lists).
"""

from __future__ import annotations

import abc
import asyncio
import math
import os
import threading
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import pytest
from neurotrack.service.mavlink.transport import MavlinkTransport, MavlinkTransportOptions
from neurotrack.service.transports.base import PoseSample, Transport
from neurotrack.service.transports.memory import MemoryTransport, MemoryVehicle

from neurotrack.geometry import Command, Pose, wrap_angle
from neurotrack.link.clock import ScaledClock

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil: MAVLink 2, signing
from pymavlink import mavutil

mavlink = mavutil.mavlink


@dataclass(frozen=True)
class PeerCommand:
    """A command as the vehicle side read it off the wire.

    Attributes:
        v_mps: forward speed [m/s].
        left_turn_rad_s: turn rate [rad/s], positive = counter-clockwise (left),
            decoded by the peer from its own wire convention.
        raw: the wire object (a pymavlink message, a CAN frame, a Command).
    """

    v_mps: float
    left_turn_rad_s: float
    raw: Any


class TransportPeer(abc.ABC):
    """The vehicle end of a transport under test."""

    pose_tolerance_m: ClassVar[float] = 1e-5
    heading_tolerance_rad: ClassVar[float] = 1e-5

    @abc.abstractmethod
    async def start(self) -> None:
        """Begin to be heard by the transport (heartbeats, link alive)."""

    @abc.abstractmethod
    async def send_pose(self, pose: Pose) -> None:
        """Put one ENU pose on the wire in the vehicle's own encoding."""

    @abc.abstractmethod
    async def next_command(self, timeout_s: float) -> PeerCommand | None:
        """The next command the transport sent, or None if none came in time."""

    @abc.abstractmethod
    async def stop(self) -> None:
        """Release the peer's own resources. Idempotent."""


async def _next_pose(transport: Transport, deadline_s: float = 5.0) -> PoseSample:
    async with asyncio.timeout(deadline_s):
        while True:
            event = await transport.recv()
            if isinstance(event, PoseSample):
                return event


async def _open_with_peer(transport: Transport, peer: TransportPeer) -> None:
    opening = asyncio.create_task(transport.open())
    await peer.start()
    await asyncio.wait_for(opening, 10.0)


def _resource_counts() -> tuple[int, int]:
    return len(os.listdir("/proc/self/fd")), threading.active_count()


class TransportContract:
    """Claims every transport keeps. Subclasses provide the ``pair`` fixture."""

    OPEN_WAITS_FOR_PEER: ClassVar[bool] = True

    @pytest.fixture
    def pair(self) -> tuple[Transport, TransportPeer]:
        raise NotImplementedError("a backend's subclass provides the pair fixture")

    async def test_open_returns_once_the_peer_is_heard(
        self, pair: tuple[Transport, TransportPeer]
    ) -> None:
        transport, peer = pair
        await _open_with_peer(transport, peer)
        assert transport.is_open

    async def test_open_does_not_return_before_the_peer_is_heard(
        self, pair: tuple[Transport, TransportPeer]
    ) -> None:
        if not self.OPEN_WAITS_FOR_PEER:
            pytest.skip("this backend's open() does not wait for a peer (by design)")
        transport, peer = pair
        opening = asyncio.create_task(transport.open())
        await asyncio.sleep(0.5)
        assert not opening.done()
        await peer.start()
        await asyncio.wait_for(opening, 10.0)

    @pytest.mark.parametrize(
        "pose",
        [Pose(3.25, -1.5, 2.0), Pose(-40.0, 12.5, -0.3), Pose(0.5, 0.25, 3.1)],
        ids=["second-quadrant-heading", "negative-heading", "near-pi"],
    )
    async def test_a_pose_sent_by_the_peer_arrives_as_an_enu_pose_sample(
        self, pair: tuple[Transport, TransportPeer], pose: Pose
    ) -> None:
        transport, peer = pair
        await _open_with_peer(transport, peer)
        await peer.send_pose(pose)
        sample = await _next_pose(transport)
        assert sample.pose.x == pytest.approx(pose.x, abs=peer.pose_tolerance_m)
        assert sample.pose.y == pytest.approx(pose.y, abs=peer.pose_tolerance_m)
        heading_error = wrap_angle(sample.pose.theta - pose.theta)
        assert abs(heading_error) <= peer.heading_tolerance_rad
        assert math.isfinite(sample.stamp_s)
        assert transport.counters.poses_received >= 1

    @pytest.mark.parametrize(
        "cmd", [Command(0.5, 0.3), Command(-0.2, -0.4), Command(1.5, 0.0)],
        ids=["forward-left", "reverse-right", "straight"],
    )
    async def test_a_command_arrives_at_the_peer_with_the_right_sign(
        self, pair: tuple[Transport, TransportPeer], cmd: Command
    ) -> None:
        transport, peer = pair
        await _open_with_peer(transport, peer)
        await transport.send(cmd)
        got = await peer.next_command(5.0)
        assert got is not None, "no command reached the peer"
        assert got.v_mps == pytest.approx(cmd.v, abs=1e-3)
        assert got.left_turn_rad_s == pytest.approx(cmd.w, abs=1e-3)
        assert transport.counters.commands_sent == 1

    @pytest.mark.parametrize(
        "cmd", [Command(math.nan, 0.0), Command(0.0, math.inf), Command(-math.inf, math.nan)]
    )
    async def test_non_finite_commands_are_refused_and_never_reach_the_wire(
        self, pair: tuple[Transport, TransportPeer], cmd: Command
    ) -> None:
        transport, peer = pair
        await _open_with_peer(transport, peer)
        with pytest.raises(ValueError, match="non-finite"):
            await transport.send(cmd)
        assert await peer.next_command(0.3) is None
        assert transport.counters.commands_sent == 0

    async def test_close_is_idempotent_and_leaks_no_task_or_fd(
        self, pair: tuple[Transport, TransportPeer]
    ) -> None:
        transport, peer = pair
        fds_before, threads_before = _resource_counts()
        tasks_before = asyncio.all_tasks()
        await _open_with_peer(transport, peer)
        await transport.send(Command(0.1, 0.0))
        await transport.close()
        await transport.close()
        await peer.stop()
        assert not transport.is_open
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            leaked_tasks = {t for t in asyncio.all_tasks() - tasks_before if not t.done()}
            if _resource_counts() == (fds_before, threads_before) and not leaked_tasks:
                break
            await asyncio.sleep(0.02)
        assert _resource_counts() == (fds_before, threads_before)
        assert not leaked_tasks, f"tasks left running: {leaked_tasks}"


# ---------------------------------------------------------------- memory backend


class MemoryPeer(TransportPeer):
    """The memory channel's vehicle end."""

    def __init__(self, vehicle: MemoryVehicle) -> None:
        self.vehicle = vehicle
        self._seen = 0

    async def start(self) -> None:
        self.vehicle.send_status(guided=False, armed=False)

    async def send_pose(self, pose: Pose) -> None:
        self.vehicle.send_pose(pose)

    async def next_command(self, timeout_s: float) -> PeerCommand | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            commands = self.vehicle.commands
            if len(commands) > self._seen:
                cmd = commands[self._seen][1]
                self._seen += 1
                return PeerCommand(cmd.v, cmd.w, cmd)
            await asyncio.sleep(0.01)
        return None

    async def stop(self) -> None:
        return None


class TestMemoryContract(TransportContract):
    OPEN_WAITS_FOR_PEER = False  # an in-process channel has no peer to wait for

    @pytest.fixture
    async def pair(
        self, request: pytest.FixtureRequest
    ) -> AsyncIterator[tuple[Transport, TransportPeer]]:
        clock = ScaledClock()
        name = f"contract-{request.node.name}-{id(self)}"
        transport = MemoryTransport(name, clock)
        peer = MemoryPeer(MemoryVehicle(name, clock))
        yield transport, peer
        await transport.close()
        await peer.stop()


# --------------------------------------------------------------- MAVLink backend


class FakeAutopilot(TransportPeer):
    """An ArduPilot-Rover-like MAVLink peer on a pymavlink ``mavutil`` connection.

    It connects (udpout) to the transport's udpin port once the transport has
    bound it, and then: sends HEARTBEAT (GROUND_ROVER, ARDUPILOTMEGA, custom mode,
    armed flag) every ``heartbeat_period_s``; answers SET_MESSAGE_INTERVAL (and
    honours it if ``honour_intervals``), DO_SET_MODE and ARM (refusing the first
    ``arm_refusals`` arms with ACK FAILED + STATUSTEXT, ignoring the first
    ``silent_mode_ignores`` mode sets after ACKing them, as a booting vehicle
    does; DENYING intervals shorter than ``min_interval_us``, as ArduPilot's
    scheduler does), REQUEST_MESSAGE(GPS_GLOBAL_ORIGIN), PARAM_REQUEST_READ by name
    for ``params``; streams LOCAL_POSITION_NED +
    ATTITUDE of ``pose`` if ``stream`` (1 Hz until asked otherwise). Its periods and
    boot clock run on ``monotonic`` (the loop's clock under a virtual-time loop).
    """

    def __init__(
        self,
        port: Callable[[], int | None],
        *,
        system: int = 1,
        component: int = 1,
        signing_key: bytes | None = None,
        heartbeat_period_s: float = 0.1,
        stream: bool = False,
        honour_intervals: bool = True,
        arm_refusals: int = 0,
        silent_mode_ignores: int = 0,
        min_interval_us: float = 0.0,
        monotonic: Callable[[], float] = time.monotonic,
        params: dict[str, float] | None = None,
    ) -> None:
        self._port = port
        self._now = monotonic
        self.system, self.component = system, component
        self.signing_key = signing_key
        self.heartbeat_period_s = heartbeat_period_s
        self.stream = stream
        self.origin_e7 = (-353632610, 1491652300)  # GPS_GLOBAL_ORIGIN, when asked
        self.honour_intervals = honour_intervals
        self.arm_refusals = arm_refusals
        self.silent_mode_ignores = silent_mode_ignores
        self.min_interval_us = min_interval_us
        self.params = dict(params or {})  # answered by name to PARAM_REQUEST_READ
        self.mode = 0  # MANUAL
        self.armed = False
        self.pose = Pose(0.0, 0.0, 0.0)
        self.intervals_s: dict[int, float] = {}
        self.received: list[Any] = []
        self.commands: asyncio.Queue[Any] = asyncio.Queue()
        self.conn: Any = None
        self._task: asyncio.Task[None] | None = None
        self._boot_t0 = monotonic()
        self._next_send: dict[str, float] = {}

    # -- TransportPeer

    async def start(self) -> None:
        deadline = time.monotonic() + 10.0
        while self._port() is None:
            assert time.monotonic() < deadline, "the transport never bound its port"
            await asyncio.sleep(0.005)
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self._port()}",
            source_system=self.system, source_component=self.component,
        )
        if self.signing_key is not None:
            self.conn.setup_signing(self.signing_key, sign_outgoing=True)
        self._task = asyncio.create_task(self._run())

    async def send_pose(self, pose: Pose) -> None:
        self.pose = pose
        self._send_pose()

    async def next_command(self, timeout_s: float) -> PeerCommand | None:
        try:
            msg = await asyncio.wait_for(self.commands.get(), timeout_s)
        except TimeoutError:
            return None
        # MAVLink: yaw_rate positive = clockwise = a right turn (NED).
        return PeerCommand(msg.vx, -msg.yaw_rate, msg)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await self._task
            self._task = None
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    # -- behaviour

    def boot_ms(self) -> int:
        return int((self._now() - self._boot_t0) * 1000)

    def reboot(self, origin_e7: tuple[int, int] | None = None) -> None:
        """Forget requested intervals and restart the boot clock, as a reboot does;
        ``origin_e7``: the new EKF origin (ArduPilot sets it where the rover stands)."""
        self._boot_t0 = self._now()
        self.intervals_s.clear()
        if origin_e7 is not None:
            self.origin_e7 = origin_e7

    def commands_long(self, command: int) -> list[Any]:
        return [m for m in self.received if m.get_type() == "COMMAND_LONG" and m.command == command]

    def interval_requests(self, msg_id: int) -> list[Any]:
        return [m for m in self.commands_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
                if int(m.param1) == msg_id]

    def _send_pose(self) -> None:
        # ENU -> NED done here by hand, independently of neurotrack.frames.
        p = self.pose
        yaw_ned = math.remainder(math.pi / 2 - p.theta, 2 * math.pi)
        self.conn.mav.attitude_send(self.boot_ms(), 0.0, 0.0, yaw_ned, 0.0, 0.0, 0.0)
        self.conn.mav.local_position_ned_send(self.boot_ms(), p.y, p.x, 0.0, 0.0, 0.0, 0.0)

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if self.armed else 0)
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
            self.mode, mavlink.MAV_STATE_ACTIVE,
        )

    def _due(self, name: str, period_s: float, now: float) -> bool:
        if now >= self._next_send.get(name, 0.0):
            self._next_send[name] = now + period_s
            return True
        return False

    async def _run(self) -> None:
        while True:
            now = self._now()
            if self._due("heartbeat", self.heartbeat_period_s, now):
                self._heartbeat()
            if self.stream:
                period = self.intervals_s.get(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1.0)
                if self._due("pose", period, now):
                    self._send_pose()
            for _ in range(1000):
                msg = self.conn.recv_msg()
                if msg is None:
                    break
                self._handle(msg)
            await asyncio.sleep(0.002)

    def _handle(self, msg: Any) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        self.received.append(msg)
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            self.commands.put_nowait(msg)
        elif msg.get_type() == "COMMAND_LONG":
            self._command(msg)
        elif msg.get_type() == "PARAM_REQUEST_READ" and msg.param_id in self.params:
            names = list(self.params)
            self.conn.mav.param_value_send(
                msg.param_id.encode("ascii"), self.params[msg.param_id],
                mavlink.MAV_PARAM_TYPE_REAL32, len(names), names.index(msg.param_id))

    def _ack(self, msg: Any, result: int) -> None:
        self.conn.mav.command_ack_send(msg.command, result)

    def _command(self, msg: Any) -> None:
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if 0 < msg.param2 < self.min_interval_us:
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            if self.honour_intervals and msg.param2 > 0:
                self.intervals_s[int(msg.param1)] = msg.param2 / 1e6
                self._next_send.pop("pose", None)  # the new rate applies at once
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            if self.silent_mode_ignores > 0:
                self.silent_mode_ignores -= 1
            else:
                self.mode = int(msg.param2)
        elif msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if self.arm_refusals > 0:
                self.arm_refusals -= 1
                self._ack(msg, mavlink.MAV_RESULT_FAILED)
                self.conn.mav.statustext_send(3, b"Arm: AHRS: not using configured AHRS type")
            else:
                self.armed = msg.param1 == 1.0
                self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        elif msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            if int(msg.param1) == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
                self.conn.mav.gps_global_origin_send(*self.origin_e7, 584000)


def mavlink_options(**overrides: Any) -> MavlinkTransportOptions:
    """Options for a transport listening on an ephemeral loopback port."""
    base: dict[str, Any] = {"url": "udpin:127.0.0.1:0", "stream_rate_hz": 20.0}
    base.update(overrides)
    return MavlinkTransportOptions(**base)


class TestMavlinkContract(TransportContract):
    @pytest.fixture
    async def pair(self) -> AsyncIterator[tuple[Transport, TransportPeer]]:
        transport = MavlinkTransport(mavlink_options())
        peer = FakeAutopilot(lambda: transport.link.local_port)
        yield transport, peer
        await transport.close()
        await peer.stop()

    async def test_a_left_turn_goes_out_as_a_negative_ned_yaw_rate(
        self, pair: tuple[Transport, TransportPeer]
    ) -> None:
        transport, peer = pair
        await _open_with_peer(transport, peer)
        await transport.send(Command(0.4, 0.7))  # w > 0: turning left (counter-clockwise)
        got = await peer.next_command(5.0)
        assert got is not None
        assert got.raw.yaw_rate == pytest.approx(-0.7)  # NED: positive would be clockwise
