"""MAVLink-specific claims of the MAVLink transport, against an ArduPilot-like peer.

(The stream-rate monitor alone, on fake time: tests/unit/test_mavlink_streams.py; the
transport against the real simulator: tests/sitl/test_mavlink_transport_sim.py.)

The peer (:class:`FakeAutopilot`) is a pymavlink ``mavutil`` connection on the
test side, so every field checked here is what a real autopilot would decode.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest
from neurotrack.service.mavlink.engage import EngageRefusedError
from neurotrack.service.mavlink.transport import MavlinkTransport
from neurotrack.service.transports.base import (
    GlobalOrigin,
    LinkEvent,
    LinkNotice,
    PoseSample,
    TransportError,
    VehicleStatus,
    VehicleSteering,
)

from neurotrack.geometry import Command, Pose
from neurotrack.link.clock import ScaledClock
from tests.contract.test_transport_contract import FakeAutopilot, mavlink, mavlink_options, mavutil
from tests.virtual_time import run_virtual

LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ATT = mavlink.MAVLINK_MSG_ID_ATTITUDE

Make = Callable[..., Awaitable[tuple[MavlinkTransport, FakeAutopilot]]]


@pytest.fixture
async def make() -> AsyncIterator[Make]:
    """make(fake=..., **options) -> an opened transport and its started fake autopilot."""
    made: list[tuple[MavlinkTransport, FakeAutopilot]] = []

    async def _make(
        fake: dict[str, Any] | None = None, **options: Any
    ) -> tuple[MavlinkTransport, FakeAutopilot]:
        transport = MavlinkTransport(mavlink_options(**options))
        peer = FakeAutopilot(lambda: transport.link.local_port, **(fake or {}))
        made.append((transport, peer))
        opening = asyncio.create_task(transport.open())
        await peer.start()
        await asyncio.wait_for(opening, 10.0)
        return transport, peer

    yield _make
    for transport, peer in made:
        await transport.close()
        await peer.stop()


async def wait_for(
    condition: Callable[[], bool], timeout_s: float = 10.0, what: str = "condition"
) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
        await asyncio.sleep(0.01)


async def collect(transport: MavlinkTransport, duration_s: float) -> list[LinkEvent]:
    events: list[LinkEvent] = []
    deadline = time.monotonic() + duration_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            events.append(await asyncio.wait_for(transport.recv(), left))
        except TimeoutError:
            break
    return events


async def first(transport: MavlinkTransport, kind: type[Any], timeout_s: float = 5.0) -> Any:
    async with asyncio.timeout(timeout_s):
        while True:
            event = await transport.recv()
            if isinstance(event, kind):
                return event


# ------------------------------------------------------------------ stream rates


async def test_open_requests_position_and_attitude_at_the_configured_rate(make: Make) -> None:
    _, peer = await make(stream_rate_hz=25.0)
    await wait_for(lambda: bool(peer.interval_requests(LPN) and peer.interval_requests(ATT)))
    for msg in peer.interval_requests(LPN) + peer.interval_requests(ATT):
        assert msg.param2 == pytest.approx(40_000.0)  # [us] = 1 / 25 Hz
        assert (msg.target_system, msg.target_component) == (1, 1)


@pytest.mark.parametrize(("min_interval_us", "granted_hz", "asked_us"), [
    (25_000.0, 40.0, [20_000, 25_000]),  # ArduPilot at SCHED_LOOP_RATE 50
    (60_000.0, 10.0, [20_000, 25_000, 40_000, 50_000, 100_000]),  # a slow loop
])
async def test_a_denied_stream_rate_steps_down_to_the_fastest_the_autopilot_grants(
        make: Make, caplog: pytest.LogCaptureFixture, min_interval_us: float, granted_hz: float,
        asked_us: list[int]) -> None:
    caplog.set_level("INFO", logger="neurotrack.service.mavlink.transport")
    transport, peer = await make(fake={"min_interval_us": min_interval_us}, stream_rate_hz=50.0)
    await wait_for(lambda: transport.granted_rate_hz(LPN) == granted_hz
                   and transport.granted_rate_hz(ATT) == granted_hz, what="both granted")
    for stream in (LPN, ATT):
        assert [round(m.param2) for m in peer.interval_requests(stream)] == asked_us
    grants = [r.getMessage() for r in caplog.records if "stream_rate_granted" in r.getMessage()]
    assert len(grants) == 2  # once per stream
    assert f"stream=LOCAL_POSITION_NED rate_hz={granted_hz:g} asked_hz=50" in "".join(grants)
    assert transport.counters.extra.get("commands_refused", 0) == 0  # negotiated, not an error


def test_re_requests_the_interval_when_a_gcs_lowers_the_rate() -> None:
    # On virtual time (tests/virtual_time.py): both ends read the loop's clock, so the
    # stream runs at exactly 20 Hz as the transport measures it, however busy the
    # machine is; on the real clock a loaded machine slowed the stream and a correct
    # re-request made this fail.
    async def main() -> None:
        loop = asyncio.get_running_loop()
        transport = MavlinkTransport(mavlink_options(rerequest_interval_s=0.5, clock=loop.time))
        peer = FakeAutopilot(lambda: transport.link.local_port, stream=True,
                             monotonic=loop.time)
        try:
            opening = asyncio.create_task(transport.open())
            await peer.start()
            await asyncio.wait_for(opening, 10.0)
            await wait_for(lambda: peer.intervals_s.get(LPN) == pytest.approx(0.05),
                           what="20 Hz")
            await asyncio.sleep(2.0)  # 2 s of loop time at the requested rate: no new request
            settled = len(peer.interval_requests(LPN))
            assert settled == 1
            peer.intervals_s[LPN] = 1.0  # a ground station overwrites our rate with 1 Hz
            await wait_for(lambda: len(peer.interval_requests(LPN)) > settled,
                           what="a re-request")
            await wait_for(lambda: peer.intervals_s[LPN] == pytest.approx(0.05),
                           what="20 Hz again")
            assert transport.counters.extra.get("autopilot_reboots", 0) == 0
        finally:
            await transport.close()
            await peer.stop()

    run_virtual(main)


async def test_keeps_re_requesting_while_the_autopilot_ignores_the_request(make: Make) -> None:
    _, peer = await make(
        fake={"stream": True, "honour_intervals": False}, rerequest_interval_s=0.5
    )
    await wait_for(lambda: len(peer.interval_requests(LPN)) >= 3, what="three requests")


async def test_re_requests_at_once_when_the_autopilot_reboots(make: Make) -> None:
    # A long re-request interval: only the reboot (boot time going backwards) can trigger it.
    transport, peer = await make(fake={"stream": True}, rerequest_interval_s=60.0)
    await wait_for(lambda: peer.intervals_s.get(LPN) == pytest.approx(0.05), what="20 Hz")
    await asyncio.sleep(1.2)  # boot time must be > 1 s for a reboot to be told from jitter
    requests = len(peer.interval_requests(LPN))
    peer.reboot()
    await wait_for(lambda: len(peer.interval_requests(LPN)) > requests, 5.0, "a re-request")
    assert transport.counters.extra["autopilot_reboots"] == 1


# --------------------------------------------------------------- pose and status


async def test_pose_from_another_system_or_component_is_ignored_and_counted(make: Make) -> None:
    transport, peer = await make()
    intruders = [
        mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{transport.link.local_port}", source_system=s, source_component=c
        )
        for s, c in [(2, 1), (1, 2)]
    ]
    try:
        for conn in intruders:
            conn.mav.attitude_send(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            conn.mav.local_position_ned_send(1000, 99.0, 99.0, 0.0, 0.0, 0.0, 0.0)
        await peer.send_pose(Pose(1.0, 2.0, 0.0))
        events = await collect(transport, 1.0)
    finally:
        for conn in intruders:
            conn.close()
    poses = [e.pose for e in events if isinstance(e, PoseSample)]
    assert poses
    assert all((p.x, p.y) == pytest.approx((1.0, 2.0)) for p in poses)
    assert transport.counters.poses_rejected == 2
    assert transport.counters.extra["wrong_source"] == 2


async def test_non_finite_pose_is_rejected_counted_and_the_next_good_one_accepted(
    make: Make,
) -> None:
    transport, peer = await make()
    peer.conn.mav.attitude_send(peer.boot_ms(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    peer.conn.mav.local_position_ned_send(peer.boot_ms(), math.nan, 1.0, 0.0, 0.0, 0.0, 0.0)
    await peer.send_pose(Pose(4.0, 5.0, 1.0))
    sample = await first(transport, PoseSample)
    assert (sample.pose.x, sample.pose.y) == pytest.approx((4.0, 5.0))
    assert transport.counters.poses_rejected == 1
    assert transport.counters.extra["non_finite_pose"] == 1


async def test_position_without_a_fresh_attitude_is_not_a_pose(make: Make) -> None:
    transport, peer = await make()
    peer.conn.mav.local_position_ned_send(peer.boot_ms(), 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    events = await collect(transport, 0.5)
    assert not [e for e in events if isinstance(e, PoseSample)]
    assert transport.counters.extra["pose_without_attitude"] == 1


async def test_an_attitude_from_another_moment_is_not_paired_with_a_position(
    make: Make,
) -> None:
    transport, peer = await make()
    peer.conn.mav.attitude_send(5_000, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # taken at 5.0 s
    peer.conn.mav.local_position_ned_send(7_000, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # at 7.0 s
    peer.conn.mav.attitude_send(7_010, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    peer.conn.mav.local_position_ned_send(7_020, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0)
    sample = await first(transport, PoseSample)
    assert (sample.pose.x, sample.pose.y, sample.pose.theta) == pytest.approx(
        (4.0, 3.0, math.pi / 2)
    )
    assert transport.counters.extra["pose_without_attitude"] == 1


async def test_pose_is_stamped_on_the_daemon_clock(make: Make) -> None:
    clock = ScaledClock(speedup=7.0)
    transport, peer = await make(clock=clock.now)
    before = clock.now()
    await peer.send_pose(Pose(0.0, 0.0, 0.0))
    sample = await first(transport, PoseSample)
    assert before <= sample.stamp_s <= clock.now()
    assert sample.source_time_s == pytest.approx(peer.boot_ms() / 1000.0, abs=1.0)


async def test_heartbeat_reports_guided_and_armed_as_vehicle_status(make: Make) -> None:
    transport, peer = await make()
    peer.mode, peer.armed = 15, True
    async with asyncio.timeout(5.0):
        while not (status := await first(transport, VehicleStatus)).engaged:
            pass
    assert status.mode_name == "GUIDED"
    peer.mode = 4
    async with asyncio.timeout(5.0):
        while (status := await first(transport, VehicleStatus)).guided:
            pass
    assert (status.mode_name, status.armed, status.engaged) == ("HOLD", True, False)


async def test_chunked_statustext_arrives_as_one_notice(make: Make) -> None:
    transport, peer = await make()
    peer.conn.mav.statustext_send(4, b"Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IG", 7, 0)
    peer.conn.mav.statustext_send(4, b"NORE in mask", 7, 1)
    notice = await first(transport, LinkNotice)
    assert notice.text == "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask"
    assert notice.severity == 4


async def test_global_origin_is_requested_and_reported(make: Make) -> None:
    transport, _ = await make()
    origin = await first(transport, GlobalOrigin)
    assert (origin.lat_deg, origin.lon_deg, origin.alt_m) == pytest.approx(
        (-35.363261, 149.16523, 584.0)
    )


async def test_after_a_reboot_the_origin_is_asked_again_and_the_new_one_reported(
        make: Make) -> None:
    """ArduPilot sends GPS_GLOBAL_ORIGIN only when asked, and a rebooted one sets a new
    origin where the rover stands: without asking again the daemon would place every
    waypoint around the old one."""
    transport, peer = await make(fake={"stream": True})
    first_origin = await first(transport, GlobalOrigin)
    assert first_origin.lat_deg == pytest.approx(-35.363261)
    await asyncio.sleep(1.2)  # boot time must be > 1 s for a reboot to be told from jitter
    peer.reboot(origin_e7=(-353632160, 1491652300))  # 5 m north
    moved = await first(transport, GlobalOrigin)
    assert moved.lat_deg == pytest.approx(-35.363216)
    assert transport.counters.extra["autopilot_reboots"] == 1


@pytest.mark.parametrize(("servo1", "servo3", "kind"), [
    (26.0, 70.0, "car"),  # ardurover --model rover: GroundSteering, Throttle
    (73.0, 74.0, "skid"),  # --model rover-skid: ThrottleLeft, ThrottleRight
])
async def test_the_steering_kind_is_read_from_the_autopilot_s_servo_functions(
        make: Make, servo1: float, servo3: float, kind: str) -> None:
    transport, peer = await make(fake={"params": {"SERVO1_FUNCTION": servo1,
                                                  "SERVO3_FUNCTION": servo3}})
    steering = await first(transport, VehicleSteering)
    assert steering.kind == kind
    assert steering.evidence == f"SERVO1_FUNCTION={servo1:g},SERVO3_FUNCTION={servo3:g}"
    asked = {m.param_id for m in peer.received if m.get_type() == "PARAM_REQUEST_READ"}
    assert asked == {"SERVO1_FUNCTION", "SERVO3_FUNCTION"}


async def test_servo_functions_that_say_neither_car_nor_skid_report_no_steering_kind(
        make: Make) -> None:
    transport, peer = await make(fake={"params": {"SERVO1_FUNCTION": 1.0,
                                                  "SERVO3_FUNCTION": 1.0}})
    await wait_for(lambda: sum(m.get_type() == "PARAM_REQUEST_READ"
                               for m in peer.received) >= 2, what="the two reads")
    events = await collect(transport, 1.0)
    assert not [e for e in events if isinstance(e, VehicleSteering)]


async def test_open_gives_up_with_a_clear_error_when_no_heartbeat_comes() -> None:
    transport = MavlinkTransport(mavlink_options(open_timeout_s=0.5))
    with pytest.raises(TransportError, match=r"no HEARTBEAT from autopilot \(1, 1\)"):
        await transport.open()
    await transport.close()
    assert not transport.link.is_open


# ---------------------------------------------------------------------- setpoints


async def test_setpoints_are_body_ned_with_type_mask_1511(make: Make) -> None:
    transport, peer = await make()
    await transport.send(Command(1.25, 0.5))
    got = await peer.next_command(5.0)
    assert got is not None
    msg = got.raw
    assert (msg.coordinate_frame, msg.type_mask) == (8, 1511)
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
    assert (msg.vx, msg.vy, msg.vz) == (1.25, 0.0, 0.0)
    assert (msg.afx, msg.afy, msg.afz) == (0.0, 0.0, 0.0)
    assert msg.yaw_rate == pytest.approx(-0.5)
    assert peer.conn.WIRE_PROTOCOL_VERSION == "2.0"


async def test_our_heartbeat_announces_an_onboard_controller_on_191(make: Make) -> None:
    _, peer = await make()
    await wait_for(lambda: any(m.get_type() == "HEARTBEAT" for m in peer.received))
    beat = next(m for m in peer.received if m.get_type() == "HEARTBEAT")
    assert (beat.get_srcSystem(), beat.get_srcComponent()) == (1, 191)
    assert (beat.type, beat.autopilot) == (
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
    )


# --------------------------------------------------------------------- engagement


async def test_auto_engage_retries_arming_while_the_vehicle_refuses(make: Make) -> None:
    transport, peer = await make(fake={"arm_refusals": 2}, auto_engage=True, engage_retry_s=0.4)
    await asyncio.wait_for(transport.engage(), 20.0)
    assert (peer.mode, peer.armed) == (15, True)
    assert len(peer.commands_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)) >= 3
    status = transport.vehicle_status
    assert status is not None
    assert status.engaged
    assert transport.counters.extra["commands_refused"] >= 2
    notices = [e for e in await collect(transport, 0.3) if isinstance(e, LinkNotice)]
    assert any(n.text.startswith("Arm: AHRS") for n in notices)


async def test_auto_engage_confirms_guided_from_heartbeat_not_from_the_ack(make: Make) -> None:
    # The vehicle ACKs the first mode change and then stays in MANUAL (start-up overwrote it).
    transport, peer = await make(
        fake={"silent_mode_ignores": 1}, auto_engage=True, engage_retry_s=0.4
    )
    await asyncio.wait_for(transport.engage(), 20.0)
    kinds = [m.command for m in peer.received if m.get_type() == "COMMAND_LONG"]
    engage_kinds = [k for k in kinds if k in (176, 400)]
    assert engage_kinds[:2] == [176, 176], "GUIDED must be re-sent before arming"
    assert 400 in engage_kinds
    assert (peer.mode, peer.armed) == (15, True)


async def test_without_auto_engage_no_mode_or_arm_command_is_ever_sent(make: Make) -> None:
    transport, peer = await make(auto_engage=False)
    await asyncio.wait_for(transport.engage(), 1.0)
    for _ in range(20):
        await transport.send(Command(0.3, 0.1))
        await asyncio.sleep(0.05)
    await collect(transport, 0.3)
    assert peer.commands_long(mavlink.MAV_CMD_DO_SET_MODE) == []
    assert peer.commands_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == []
    assert (peer.mode, peer.armed) == (0, False)


def _status_is(transport: MavlinkTransport, guided: bool, armed: bool) -> Callable[[], bool]:
    def check() -> bool:
        s = transport.vehicle_status
        return s is not None and (s.guided, s.armed) == (guided, armed)
    return check


async def test_auto_engage_completes_arming_a_vehicle_already_in_guided(make: Make) -> None:
    transport, peer = await make(auto_engage=True, engage_retry_s=0.4)
    peer.mode = 15
    await wait_for(_status_is(transport, True, False), what="GUIDED, disarmed")
    await asyncio.wait_for(transport.engage(), 20.0)
    assert (peer.mode, peer.armed) == (15, True)
    assert peer.commands_long(mavlink.MAV_CMD_DO_SET_MODE) == []


async def test_auto_engage_never_switches_an_armed_vehicle_out_of_its_mode(make: Make) -> None:
    # Someone is driving the rover in MANUAL when the daemon starts.
    transport, peer = await make(auto_engage=True, engage_retry_s=0.4)
    peer.armed = True
    await wait_for(_status_is(transport, False, True), what="MANUAL, armed")
    with pytest.raises(EngageRefusedError, match="armed in MANUAL"):
        await asyncio.wait_for(transport.engage(), 20.0)
    await collect(transport, 0.5)
    assert peer.commands_long(mavlink.MAV_CMD_DO_SET_MODE) == []
    assert peer.commands_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == []
    assert (peer.mode, peer.armed) == (0, True)
    assert transport.counters.extra["engage_refused"] == 1


async def test_auto_engage_gives_up_when_the_pilot_leaves_guided_during_the_attempt(
    make: Make,
) -> None:
    # GUIDED is confirmed, arming is refused for a while, and the pilot switches to
    # MANUAL: engage must not take the vehicle back to GUIDED.
    transport, peer = await make(fake={"arm_refusals": 1000}, auto_engage=True,
                                 engage_retry_s=0.2)
    engaging = asyncio.create_task(transport.engage())
    try:
        await wait_for(_status_is(transport, True, False), what="GUIDED confirmed")
        await wait_for(lambda: len(peer.commands_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)) >= 2,
                       what="arming retried")
        peer.mode = 0  # the pilot takes over
        mode_sets = len(peer.commands_long(mavlink.MAV_CMD_DO_SET_MODE))
        with pytest.raises(EngageRefusedError, match="left GUIDED for MANUAL"):
            await asyncio.wait_for(asyncio.shield(engaging), 10.0)
    finally:
        engaging.cancel()
        with contextlib.suppress(asyncio.CancelledError, EngageRefusedError):
            await engaging
    arms = len(peer.commands_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM))
    await collect(transport, 1.0)  # five retry periods: nothing more goes out
    assert len(peer.commands_long(mavlink.MAV_CMD_DO_SET_MODE)) == mode_sets
    assert len(peer.commands_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)) == arms
    assert (peer.mode, peer.armed) == (0, False)


@pytest.mark.parametrize(
    ("field", "value"),
    [("stream_rate_hz", 0.0), ("autopilot_component", 0), ("engage_retry_s", -1.0),
     ("open_timeout_s", 0.0), ("min_rate_fraction", 1.5)],
)
def test_out_of_range_options_are_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"{field}={value!r}"):
        mavlink_options(**{field: value})


# ------------------------------------------------------------------ freshness from time_boot_ms


async def _poses_until(transport: MavlinkTransport, last_y: float) -> list[float]:
    """The ENU y of every pose received, up to and including one at ``last_y``."""
    ys: list[float] = []
    while not ys or ys[-1] != last_y:
        ys.append((await first(transport, PoseSample, timeout_s=10.0)).pose.y)
    return ys


async def test_a_pose_whose_time_boot_ms_does_not_advance_is_a_duplicate_not_a_pose(
        make: Make) -> None:
    transport, peer = await make()
    stamp = peer.boot_ms()
    sent = [(stamp, 1.0), (stamp, 1.0), (stamp, 2.0), (stamp + 20, 3.0)]
    for boot_ms, north in sent:  # a repeat, a new value with the old stamp, a new pose
        peer.conn.mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        peer.conn.mav.local_position_ned_send(boot_ms, north, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert await _poses_until(transport, 3.0) == [1.0, 3.0]  # ENU y = NED north
    assert transport.counters.extra["duplicate_poses"] == 2


async def test_an_older_time_boot_ms_is_out_of_order_and_one_far_older_is_a_reboot(
        make: Make) -> None:
    transport, peer = await make()
    stamp = 50_000
    sent = [(stamp, 1.0), (stamp - 200, 2.0), (stamp - 40_000, 3.0)]  # late; then rebooted
    for boot_ms, north in sent:
        peer.conn.mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        peer.conn.mav.local_position_ned_send(boot_ms, north, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert await _poses_until(transport, 3.0) == [1.0, 3.0]
    assert transport.counters.extra["out_of_order_poses"] == 1
    assert transport.counters.extra["autopilot_reboots"] >= 1


async def test_time_boot_ms_wrapping_after_49_days_is_neither_a_reboot_nor_old(
        make: Make) -> None:
    transport, peer = await make()
    for boot_ms, north in [((1 << 32) - 3000, 1.0), (2000, 2.0)]:
        peer.conn.mav.attitude_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        peer.conn.mav.local_position_ned_send(boot_ms, north, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert await _poses_until(transport, 2.0) == [1.0, 2.0]
    assert transport.counters.extra.get("autopilot_reboots", 0) == 0


async def test_heartbeats_are_asked_for_at_10_hz_so_an_arming_is_seen_within_a_tenth(
        make: Make) -> None:
    transport, peer = await make()
    hb = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    await wait_for(lambda: hb in peer.intervals_s, what="a HEARTBEAT interval request")
    assert peer.intervals_s[hb] == pytest.approx(0.1)
    assert transport.counters.extra.get("stream_requests", 0) == len(
        [m for m in peer.received if m.get_type() == "COMMAND_LONG"
         and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and int(m.param1) != hb])
