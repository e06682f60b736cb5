"""Cost of the daemon's MAVLink side, against bare pymavlink measured in the same run.

Rows (medians over ``--repeats`` batches of ``--n`` operations):

* ``pose in``: bytes of one ATTITUDE + LOCAL_POSITION_NED pair from the autopilot ->
  ``MavlinkLink.feed`` -> parser, signing check, handlers -> ``MavlinkTransport``
  pairing and NED->ENU -> a ``PoseSample`` on the event queue. Baseline: pymavlink
  ``parse_buffer`` of the same bytes (parsing alone).
* ``setpoint out``: ``MavlinkTransport.setpoint_message`` + ``MavlinkLink.send`` (pack,
  sequence, sign, hand to the wire; a udpin wire with no peer, so no socket cost).
  Baseline: pymavlink encode + pack of the same message.
* both again with MAVLink 2 signing on (SHA-256 per frame; baseline signed too).
* ``udp round trip``: a setpoint from one ``MavlinkLink`` (udpout) to another
  (udpin) that answers with a NAMED_VALUE_FLOAT, on one event loop over loopback.
  Baseline: the same ping-pong of raw datagrams through asyncio, without MAVLink.

    python benchmarks/bench_mavlink_link.py [--n 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import time
from collections.abc import Callable
from typing import Any

from neurotrack.service.mavlink.link import MavlinkLink
from neurotrack.service.mavlink.transport import MavlinkTransport, MavlinkTransportOptions
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from neurotrack.geometry import Command

KEY = bytes(range(32))


def _signed(mav: Any) -> Any:
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = KEY, True, 3
    mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return mav


def _pose_frames(autopilot: Any, count: int, first_ms: int) -> list[bytes]:
    frames = []
    for i in range(first_ms, first_ms + count):  # boot time moves on: no "reboot"
        att = autopilot.attitude_encode(i, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0).pack(autopilot)
        lpn = autopilot.local_position_ned_encode(i, 1.0, 2.0, 0.0, 0, 0, 0).pack(autopilot)
        frames.append(bytes(att) + bytes(lpn))
    return frames


def _time_per_op(batch: Callable[[], None], n: int, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        batch()
        samples.append((time.perf_counter() - start) / n)
    return statistics.median(samples)


def bench_pose_in(n: int, repeats: int, signed: bool) -> tuple[float, float]:
    key = KEY if signed else None
    transport = MavlinkTransport(MavlinkTransportOptions(url="udpin:127.0.0.1:0", signing_key=key))
    ours, base = [], []
    autopilot = mavlink2.MAVLink(None, 1, 1)
    if signed:
        _signed(autopilot)
    for repeat in range(repeats):
        frames = _pose_frames(autopilot, n, repeat * n)
        start = time.perf_counter()
        for frame in frames:  # the bounded event queue drops its oldest: part of the path
            transport.link.feed(frame)
        ours.append((time.perf_counter() - start) / n)
        parser = _signed(mavlink2.MAVLink(None)) if signed else mavlink2.MAVLink(None)
        parser.signing.sign_outgoing = False
        start = time.perf_counter()
        for frame in frames:
            parser.parse_buffer(frame)
        base.append((time.perf_counter() - start) / n)
    assert transport.counters.poses_received == n * repeats, transport.counters
    return statistics.median(ours), statistics.median(base)


async def bench_setpoint_out(n: int, repeats: int, signed: bool) -> tuple[float, float]:
    key = KEY if signed else None
    transport = MavlinkTransport(MavlinkTransportOptions(url="udpin:127.0.0.1:0", signing_key=key))
    link = transport.link
    await link.open()  # udpin with no peer yet: frames are packed, then dropped (no socket cost)
    cmd = Command(0.8, -0.2)

    def ours() -> None:
        for _ in range(n):
            link.send(transport.setpoint_message(cmd))

    mav = mavlink2.MAVLink(None, 1, 191)
    if signed:
        _signed(mav)

    def base() -> None:
        for i in range(n):
            mav.set_position_target_local_ned_encode(
                i, 1, 1, 8, 1511, 0, 0, 0, 0.8, 0, 0, 0, 0, 0, 0, 0.2).pack(mav)

    try:
        return _time_per_op(ours, n, repeats), _time_per_op(base, n, repeats)
    finally:
        await link.close()


async def _rtt_mavlink(n: int) -> list[float]:
    answers: asyncio.Queue[None] = asyncio.Queue()
    server = MavlinkLink("udpin:127.0.0.1:0", name="srv", source_component=1, heartbeat_rate_hz=0)
    server.add_handler(lambda m, link: link.send(link.mav.named_value_float_encode(0, b"A", 1.0))
                       if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" else None)
    await server.open()
    client = MavlinkLink(f"udpout:127.0.0.1:{server.local_port}", name="cli", heartbeat_rate_hz=0)
    client.add_handler(lambda m, _l: answers.put_nowait(None)
                       if m.get_type() == "NAMED_VALUE_FLOAT" else None)
    await client.open()
    out: list[float] = []
    try:
        for i in range(n):
            start = time.perf_counter()
            client.send(client.mav.set_position_target_local_ned_encode(
                i, 1, 1, 8, 1511, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0.1))
            await asyncio.wait_for(answers.get(), 2.0)
            out.append(time.perf_counter() - start)
    finally:
        await client.close()
        await server.close()
    return out


class _Echo(asyncio.DatagramProtocol):
    def __init__(self, answers: asyncio.Queue[None] | None) -> None:
        self.answers = answers
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        if self.answers is None:
            self.transport.sendto(data, addr)
        else:
            self.answers.put_nowait(None)


async def _rtt_raw(n: int) -> list[float]:
    loop = asyncio.get_running_loop()
    answers: asyncio.Queue[None] = asyncio.Queue()
    srv, _ = await loop.create_datagram_endpoint(lambda: _Echo(None), local_addr=("127.0.0.1", 0))
    port = srv.get_extra_info("sockname")[1]
    cli, _ = await loop.create_datagram_endpoint(lambda: _Echo(answers),
                                                 remote_addr=("127.0.0.1", port))
    out: list[float] = []
    try:
        payload = b"x" * 53  # the size of a SET_POSITION_TARGET_LOCAL_NED frame
        for _ in range(n):
            start = time.perf_counter()
            cli.sendto(payload)
            await asyncio.wait_for(answers.get(), 2.0)
            out.append(time.perf_counter() - start)
    finally:
        cli.close()
        srv.close()
    return out


def _row(name: str, ours_s: float, base_s: float, base_name: str) -> str:
    return (f"| {name:<26} | {ours_s * 1e6:9.2f} | {base_s * 1e6:9.2f} | "
            f"{ours_s / base_s:6.2f} | {base_name:<28} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2000, help="operations per batch")
    parser.add_argument("--repeats", type=int, default=5, help="batches (median taken)")
    args = parser.parse_args()
    rows = [
        f"| {'operation':<26} | {'ours [us]':>9} | {'base [us]':>9} | {'ratio':>6} | "
        f"{'baseline':<28} |",
        "|---|---:|---:|---:|---|",
    ]
    for signed in (False, True):
        tag = " (signed)" if signed else ""
        rows.append(_row("pose in" + tag, *bench_pose_in(args.n, args.repeats, signed),
                         "pymavlink parse only"))
        out = asyncio.run(bench_setpoint_out(args.n, args.repeats, signed))
        rows.append(_row("setpoint out" + tag, *out, "pymavlink encode + pack"))
    rtt_n = max(args.n // 4, 50)
    ours = statistics.median(asyncio.run(_rtt_mavlink(rtt_n)))
    base = statistics.median(asyncio.run(_rtt_raw(rtt_n)))
    rows.append(_row("udp round trip (median)", ours, base, "raw asyncio datagrams"))
    print(f"MAVLink side, medians of {args.repeats} batches of {args.n} "
          f"(round trip: {rtt_n} pings)")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
