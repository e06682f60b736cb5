"""One simulated rover, assembled: plant + faults + log + clock + MAVLink and/or CAN.

:class:`Simulator` builds the parts from :class:`SimOptions` (so a bad option
fails before anything runs), then :meth:`Simulator.run` runs them as tasks of
one ``TaskGroup`` on one event loop:

* the physics pump: advances the plant to the clock's ``now()`` in batches of
  fixed steps (at most ~500 wake-ups per real second, whatever the speedup),
  flushes the ground-truth log about twice a second, and ends the run at
  ``duration_s``;
* the MAVLink vehicle (:mod:`.mavlink_vehicle`), if a connection string is given;
* the CAN rover (:mod:`.can_rover`), if a CAN interface is given.

Whatever ends the run (the stop event, the duration, an error in a part), the
physics is advanced to the end time, the log is flushed and closed complete,
the link and the bus are closed. Two things keep a run from outliving its
duration: the plant never steps past ``duration_s`` (``Plant.end_s``), whichever
part asks, and :func:`cancel_parts` cancels a part again (naming it in the log)
if it is still running a second after its cancellation. The first wave saw a
16 s run log 377 s and hang: the MAVLink vehicle's loop used ``wait_for``,
which in Python 3.11 swallows a cancellation that coincides with its inner wait
ending, so under steady incoming traffic (a daemon streaming setpoints, as it
does with a lasting GPS glitch) the vehicle task ran on for ever, stepping the
physics (tests/sitl/test_sim_cli.py reproduces it against that code).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from neurotrack.link.clock import Clock, ScaledClock

from .faults import FaultSchedule
from .groundtruth import GroundTruthLog
from .mavlink_vehicle import MavlinkVehicle, VehicleConfig
from .plant import Plant, PlantConfig

if TYPE_CHECKING:
    import can

    from .can_rover import CanRover

_MIN_WAKE_REAL_S = 0.002
_FLUSH_REAL_S = 0.5
CANCEL_GRACE_REAL_S = 1.0  # a part has this long to end once cancelled [real s]
CANCEL_ATTEMPTS = 5

log = logging.getLogger("neurotrack.sim")


@dataclass(frozen=True, slots=True)
class CanOptions:
    """The CAN side of the rover.

    Attributes:
        interface: python-can interface ("socketcan", "virtual", "udp_multicast", ...).
        channel: python-can channel ("vcan0", ...).
        dbc_path: DBC with the frame layout.
        pose_rate_hz: pose frames per second [Hz].
    """

    interface: str
    channel: str
    dbc_path: Path
    pose_rate_hz: float = 50.0


@dataclass(frozen=True, slots=True)
class SimOptions:
    """Everything one simulator run needs.

    Attributes:
        plant: the rover and its sensor.
        vehicle: the MAVLink vehicle, or None for no MAVLink.
        can: the CAN rover, or None for no CAN.
        boot_mode: mode at (re)boot.
        faults: scripted faults.
        speedup: simulated seconds per real second (> 0).
        duration_s: stop after this many simulated seconds (None = until stopped).
        log_path: ground-truth CSV, or None.
    """

    plant: PlantConfig = field(default_factory=PlantConfig)
    vehicle: VehicleConfig | None = field(default_factory=VehicleConfig)
    can: CanOptions | None = None
    boot_mode: str = "MANUAL"
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    speedup: float = 1.0
    duration_s: float | None = None
    log_path: Path | None = None


class Simulator:
    """A running simulated rover; build it, then ``await run()``.

    Args:
        options: what to simulate.
        clock: the clock (default: a :class:`ScaledClock` at ``options.speedup``).

    Raises:
        ValueError: an option the parts refuse (bad link, bus, DBC, mode...).
        OSError: the log cannot be created.
    """

    def __init__(self, options: SimOptions, clock: Clock | None = None) -> None:
        if options.vehicle is None and options.can is None:
            raise ValueError("nothing to simulate: give a MAVLink link and/or a CAN interface")
        self.options = options
        self.clock: Clock = clock if clock is not None else ScaledClock(options.speedup)
        # A rover with an autopilot boots disarmed; a bare CAN rover has no arming step.
        self.plant = Plant(
            options.plant, options.faults, options.boot_mode, armed=options.vehicle is None
        )
        self.log = GroundTruthLog(options.log_path) if options.log_path is not None else None
        if self.log is not None:
            self.plant.add_listener(self.log)
        self.vehicle: MavlinkVehicle | None = None
        self.can_rover: CanRover | None = None
        self._bus: can.BusABC | None = None
        try:
            if options.vehicle is not None:
                self.vehicle = MavlinkVehicle(self.plant, options.vehicle, self.clock)
            if options.can is not None:
                self._open_can(options.can)
        except BaseException:
            self.close()
            raise
        self.end_s: float | None = None
        if options.duration_s is not None:
            self.plant.end_s = options.duration_s

    def _open_can(self, opts: CanOptions) -> None:
        from .can_rover import CanRover, open_can_bus

        bus = open_can_bus(opts.interface, opts.channel)
        self._bus = bus
        self.can_rover = CanRover(
            self.plant, bus, dbc_path=opts.dbc_path, pose_rate_hz=opts.pose_rate_hz,
            clock=self.clock,
        )

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Run until ``stop`` is set or the duration has passed; always closes cleanly."""
        stop = stop if stop is not None else asyncio.Event()
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [group.create_task(self._physics(stop), name="physics")]
                if self.vehicle is not None:
                    tasks.append(group.create_task(self.vehicle.run(), name="mavlink"))
                if self.can_rover is not None:
                    tasks.append(group.create_task(self.can_rover.run(), name="can"))
                await stop.wait()
                await cancel_parts(tasks)
        finally:
            self._finish()

    async def _physics(self, stop: asyncio.Event) -> None:
        duration = self.options.duration_s
        tick_s = max(self.plant.dt_s, _MIN_WAKE_REAL_S * self.clock.speedup)
        last_flush = time.monotonic()
        while True:
            now = self.clock.now()
            if duration is not None and now >= duration:
                stop.set()
                return
            self.plant.advance_to(now)
            if self.log is not None and time.monotonic() - last_flush > _FLUSH_REAL_S:
                self.log.flush()
                last_flush = time.monotonic()
            wake = now + tick_s
            await self.clock.sleep_until(wake if duration is None else min(wake, duration))

    def _finish(self) -> None:
        now = self.clock.now()
        duration = self.options.duration_s
        self.end_s = now if duration is None else min(now, duration)
        with contextlib.suppress(ValueError):
            self.plant.advance_to(self.end_s)
        self.close()

    def close(self) -> None:
        """Close the log, the link and the bus. Idempotent."""
        if self.log is not None:
            self.log.close()
        if self.vehicle is not None and self.vehicle.conn is not None:
            self.vehicle.conn.close()
            self.vehicle.conn = None
        bus = self._bus
        self._bus = None
        if bus is not None:
            bus.shutdown()


async def cancel_parts(
    tasks: list[asyncio.Task[None]],
    grace_real_s: float = CANCEL_GRACE_REAL_S,
    attempts: int = CANCEL_ATTEMPTS,
) -> None:
    """Cancel the parts of a run and wait until they have ended.

    A part that is still running ``grace_real_s`` [real s] after its cancellation
    swallowed it (Python 3.11's ``wait_for`` can, when its inner wait finishes at
    the same moment, and such a part then runs, and steps the physics, for ever):
    it is named in the log and cancelled again, up to ``attempts`` times, so the
    end of a run never rests on one cancellation being delivered.
    """
    for _ in range(attempts):
        pending = [task for task in tasks if not task.done()]
        if not pending:
            return
        for task in pending:
            task.cancel()
        _, still = await asyncio.wait(pending, timeout=grace_real_s)
        for task in still:
            log.error("part %r ignored its cancellation; cancelling it again", task.get_name())
