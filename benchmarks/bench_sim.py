"""Simulator speed: simulated seconds per wall second in accelerated mode.

One rover (physics 200 Hz, lag k = 10 1/s), the MAVLink vehicle on loopback UDP
with LOCAL_POSITION_NED, ATTITUDE and GLOBAL_POSITION_INT requested at 50 Hz,
and a companion in the same process and event loop (so its cost counts against
the simulator: a conservative measurement) that puts the vehicle in GUIDED,
arms it and streams BODY_NED velocity setpoints at 50 Hz simulated (at most one
per real millisecond).

For each speedup N the run lasts ``--wall-s`` x N simulated seconds. A run
*keeps up* when every pose stream arrives at >= 95 % of its 50 Hz (counted by
time_boot_ms, i.e. in simulated time) and the run took at most 10 % longer than
its ideal wall time. The table shows medians over ``--repeats`` runs; ``x 1x``
is sim s / wall s divided by the same figure of the 1x run of this invocation.
The last row is the plant alone (no I/O): physics steps per wall second.

    python benchmarks/bench_sim.py [--speedups 1,10,50,100,200] [--wall-s 2] [--repeats 3]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import time
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from neurotrack.sim.mavlink_vehicle import VehicleConfig
from neurotrack.sim.plant import Plant, PlantConfig
from neurotrack.sim.runner import SimOptions, Simulator
from pymavlink import mavutil

from neurotrack.geometry import Command
from neurotrack.link.clock import ScaledClock

mavlink: Any = mavutil.mavlink
POSE_STREAMS = {32: "LOCAL_POSITION_NED", 30: "ATTITUDE", 33: "GLOBAL_POSITION_INT"}
STREAM_HZ = 50.0


@dataclass(frozen=True)
class RunResult:
    speedup: float
    sim_s: float
    wall_s: float
    stream_hz: dict[str, float]
    setpoints_per_sim_s: float
    steps_per_wall_s: float

    @property
    def ratio(self) -> float:
        return self.sim_s / self.wall_s

    def keeps_up(self) -> bool:
        rates_ok = all(hz >= 0.95 * STREAM_HZ for hz in self.stream_hz.values())
        return rates_ok and self.wall_s <= 1.10 * self.sim_s / self.speedup


class Companion:
    """A minimal companion: counts pose messages by time_boot_ms, sends setpoints."""

    def __init__(self) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=1, source_component=191
        )
        self.port: int = self.conn.port.getsockname()[1]
        self.stamps: dict[str, list[int]] = {name: [] for name in POSE_STREAMS.values()}
        self.heard = asyncio.Event()
        self.acks: dict[int, int] = {}

    def drain(self) -> None:
        for _ in range(10_000):
            msg = self.conn.recv_msg()
            if msg is None:
                return
            kind = msg.get_type()
            self.heard.set()
            if kind in self.stamps:
                self.stamps[kind].append(msg.time_boot_ms)
            elif kind == "COMMAND_ACK":
                self.acks[msg.command] = msg.result

    async def command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.acks.pop(command, None)
        for _ in range(200):
            if command in self.acks:
                return
            if _ % 50 == 0:
                self.conn.mav.command_long_send(1, 1, command, 0, *p)
            await asyncio.sleep(0.005)
        raise RuntimeError(f"no COMMAND_ACK for {command}")

    async def setup(self) -> None:
        await asyncio.wait_for(self.heard.wait(), 10.0)
        for msg_id in POSE_STREAMS:
            await self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / STREAM_HZ)
        await self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 15)
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def stream_setpoints(self, speedup: float, stop: asyncio.Event) -> int:
        period_s = max(1.0 / STREAM_HZ / speedup, 0.001)
        sent = 0
        while not stop.is_set():
            self.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, 8, 1511, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0.3
            )
            sent += 1
            await asyncio.sleep(period_s)
        return sent


def _rate_hz(stamps_ms: list[int], t0_ms: float, t1_ms: float) -> float:
    inside = [s for s in stamps_ms if t0_ms <= s < t1_ms]
    return len(inside) / ((t1_ms - t0_ms) * 1e-3)


async def one_run(speedup: float, wall_s: float) -> RunResult:
    companion = Companion()
    loop = asyncio.get_running_loop()
    loop.add_reader(companion.conn.fd, companion.drain)
    duration_s = 2.0 + wall_s * speedup  # 2 s of set-up, then the measured part
    vehicle = VehicleConfig(url=f"udpout:127.0.0.1:{companion.port}")
    options = SimOptions(PlantConfig(), vehicle, speedup=speedup, duration_s=duration_s)
    sim = Simulator(options, ScaledClock(speedup))
    stop = asyncio.Event()
    sim_task = asyncio.create_task(sim.run(stop))
    try:
        await companion.setup()
        setup_end_sim = sim.clock.now()
        steps0 = sim.plant.step_count
        wall0 = time.perf_counter()
        sender = asyncio.create_task(companion.stream_setpoints(speedup, stop))
        await sim_task
        wall = time.perf_counter() - wall0
        sent = await sender
    finally:
        stop.set()
        loop.remove_reader(companion.conn.fd)
        companion.conn.close()
    sim_s = (sim.end_s or duration_s) - setup_end_sim
    t0_ms, t1_ms = (setup_end_sim + 0.5) * 1e3, duration_s * 1e3 - 500
    rates = {name: _rate_hz(st, t0_ms, t1_ms) for name, st in companion.stamps.items()}
    accepted = sim.vehicle.counters.get("setpoint_accepted", 0) if sim.vehicle else 0
    del sent
    return RunResult(speedup, sim_s, wall, rates, accepted / sim_s,
                     (sim.plant.step_count - steps0) / wall)


def plant_steps_per_s(steps: int = 100_000) -> float:
    plant = Plant(PlantConfig())
    plant.set_armed(True)
    plant.command(Command(1.0, 0.3), 0.0)
    t0 = time.perf_counter()
    plant.advance_to(steps * plant.dt_s)
    return steps / (time.perf_counter() - t0)


def median_result(results: list[RunResult]) -> RunResult:
    def med(values: list[float]) -> float:
        return statistics.median(values)

    names = results[0].stream_hz
    return RunResult(
        results[0].speedup,
        med([r.sim_s for r in results]),
        med([r.wall_s for r in results]),
        {n: med([r.stream_hz[n] for r in results]) for n in names},
        med([r.setpoints_per_sim_s for r in results]),
        med([r.steps_per_wall_s for r in results]),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speedups", default="1,10,50,100,200")
    parser.add_argument("--wall-s", type=float, default=2.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    speedups = [float(s) for s in args.speedups.split(",")]
    if 1.0 not in speedups:
        speedups.insert(0, 1.0)  # the baseline of the ratio column
    rows = []
    for n in speedups:
        runs = [asyncio.run(one_run(n, args.wall_s)) for _ in range(args.repeats)]
        rows.append(median_result(runs))
    base = next(r.ratio for r in rows if r.speedup == 1.0)
    print(f"Simulator speed, medians of {args.repeats} runs "
          f"(pose streams requested at {STREAM_HZ:g} Hz, physics 200 Hz)\n")
    print("| speedup | sim s | wall s | sim s / wall s | x 1x | LPN Hz | ATT Hz | GPI Hz "
          "| setpoints / sim s | physics steps / wall s | keeps up |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|")
    for r in rows:
        hz = r.stream_hz
        print(f"| {r.speedup:g}x | {r.sim_s:.1f} | {r.wall_s:.2f} | {r.ratio:.1f} | "
              f"{r.ratio / base:.1f} | {hz['LOCAL_POSITION_NED']:.1f} | {hz['ATTITUDE']:.1f} | "
              f"{hz['GLOBAL_POSITION_INT']:.1f} | {r.setpoints_per_sim_s:.1f} | "
              f"{r.steps_per_wall_s:,.0f} | {'yes' if r.keeps_up() else 'no'} |")
    plant_rates = [plant_steps_per_s() for _ in range(args.repeats)]
    steps = statistics.median(plant_rates)
    print(f"| plant only (no I/O) | | | {steps / 200.0:,.0f} | {steps / 200.0 / base:,.0f} "
          f"| | | | | {steps:,.0f} | |")
    kept = [r for r in rows if r.keeps_up()]
    best = max(kept, key=lambda r: r.speedup) if kept else None
    if best is None:
        print("\nno speedup kept up")
    else:
        verdict = "meets" if best.speedup >= 50.0 else "MISSES"
        print(f"\nfastest speedup that keeps up: {best.speedup:g}x = {best.ratio:.1f} sim s per "
              f"wall s ({verdict} the target of 50x)")


if __name__ == "__main__":
    main()
