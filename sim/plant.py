"""The simulated rover: neurotrack's rover model plus what only a simulator has.

The physics is :func:`neurotrack.rover.step_rover` (unicycle, eq 2, with first-order
actuator lag and limits) stepped at a fixed ``physics_hz``, independent of any
message rate or clock speed. Around it the plant adds

* wheel slip (the body moves at ``slip_factor`` of what the wheels are driven at),
* a sensor: Gaussian position and heading noise, a constant heading bias and a
  latency (a measurement at time t describes the true state at t - latency),
* per-message link loss and frame corruption draws for the endpoints,
* the scripted faults of :mod:`.faults`,
* a steering kind (:class:`Steering`): a skid turns in place like the unicycle; a car's
  yaw rate is bounded by its speed over its tightest turning radius, and with a zero
  speed target under ArduPilot's ATC_STOP_SPEED it coasts (ArduPilot cuts the throttle
  there; its SITL car rolls on, docs/ARDUPILOT.md, "Where our simulator and ArduPilot
  differ"), and
* the vehicle state an endpoint needs to share: mode, armed, reboots.

Noise is drawn once per physics step from a seeded generator, so a run is
reproducible given its seed and the command sequence, and two messages built
from the same instant (LOCAL_POSITION_NED and ATTITUDE) agree. Link-loss draws
come from a second generator, so changing message rates never changes the noise.

Commands carry a timestamp: a command stamped t applies from the first physics
step that starts at or after t. The plant steps lazily: :meth:`Plant.advance_to`
(also called by :meth:`Plant.measure`) computes every step up to a time, so
batching steps at high speedups gives exactly the same trajectory.

The plant applies the command only while armed and not rebooting; any mode or
arm change stops the rover (as ArduPilot's modes start from a stop). Which
modes accept setpoints is the endpoint's business (the MAVLink vehicle accepts
them only in GUIDED).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from neurotrack.geometry import STOP, Command, Pose, wrap_angle
from neurotrack.link.ardupilot import VEHICLE_MODES
from neurotrack.rover import RoverLimits, RoverParams, RoverState, step_rover

from .faults import Fault, FaultSchedule

_NOISE_BLOCK = 4096
HISTORY_S = 2.0  # how far back measure() can look beyond the sensor latency [s]
_EPS_S = 1e-9


@dataclass(frozen=True, slots=True)
class SensorModel:
    """What the rover's pose sensor gets wrong.

    Attributes:
        position_sigma_m: standard deviation of x and y noise [m].
        heading_sigma_rad: standard deviation of heading noise [rad].
        heading_bias_rad: constant heading offset [rad].
        latency_s: age of every measurement [s], in [0, 10].
        loss_probability: probability that any one message is lost, in [0, 1].
    """

    position_sigma_m: float = 0.0
    heading_sigma_rad: float = 0.0
    heading_bias_rad: float = 0.0
    latency_s: float = 0.0
    loss_probability: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_sigma_m", "heading_sigma_rad", "latency_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if not math.isfinite(self.heading_bias_rad):
            raise ValueError(f"heading_bias_rad must be finite, got {self.heading_bias_rad}")
        if self.latency_s > 10.0:
            raise ValueError(f"latency_s must be <= 10, got {self.latency_s}")
        if not 0.0 <= self.loss_probability <= 1.0:
            raise ValueError(f"loss_probability must be within [0, 1], got {self.loss_probability}")


def default_rover_params() -> RoverParams:
    """A small skid-steer rover: 2 m/s, 2 m/s^2, 2 rad/s, 6 rad/s^2, lag k = 10 1/s."""
    limits = RoverLimits(
        max_speed_mps=2.0, max_accel_mps2=2.0, max_yaw_rate_rad_s=2.0, max_yaw_accel_rad_s2=6.0
    )
    return RoverParams(lag_k=10.0, limits=limits)


UNKNOWN, CAR, SKID = "unknown", "car", "skid"
STEERING_KINDS = (UNKNOWN, CAR, SKID)


@dataclass(frozen=True, slots=True)
class Steering:
    """How the simulated rover steers.

    Attributes:
        kind: ``"unknown"`` (the unicycle, and an autopilot that answers no steering
            parameters), ``"skid"`` (the unicycle: it turns in place) or ``"car"``.
        min_turn_radius_m: a car's tightest turn [m]: |w| <= |v| / radius, so it
            cannot turn in place (ArduPilot's SITL car: ~0.9 m; a vx 0, 0.5 rad/s
            setpoint turned it 0.00 rad in 4 s).
        stop_speed_mps: ATC_STOP_SPEED [m/s]: a car with a zero speed target at or under
            it has its throttle cut and coasts (ArduPilot's ``get_throttle_out_stop``).
        coast_tau_s: a coasting car's speed decays with this time constant [s]
            (ArduPilot's SITL car: 0.074 m/s to 0 in ~2.7 s in its dataflash THR).
    """

    kind: str = UNKNOWN
    min_turn_radius_m: float = 0.9
    stop_speed_mps: float = 0.1
    coast_tau_s: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in STEERING_KINDS:
            raise ValueError(f"steering kind must be one of {', '.join(STEERING_KINDS)}, "
                             f"got {self.kind!r}")
        for name in ("min_turn_radius_m", "stop_speed_mps", "coast_tau_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"steering {name} must be a finite number > 0, got {value}")

    def drive(self, cmd: Command, state: RoverState, lag_k: float | None, dt_s: float) -> Command:
        """The command the wheels get over one step from ``state`` (a car's rules)."""
        if self.kind != CAR:
            return cmd
        v = cmd.v
        if cmd.v == 0.0 and abs(state.v) <= self.stop_speed_mps:
            # Throttle cut: the speed decays by exp(-t / tau). Through a first-order lag
            # of rate k that is the demand v (1 - 1 / (k tau)); ideal actuators take the
            # decayed speed itself.
            v = (state.v * math.exp(-dt_s / self.coast_tau_s) if lag_k is None
                 else state.v * (1.0 - 1.0 / (lag_k * self.coast_tau_s)))
        w_max = abs(state.v) / self.min_turn_radius_m
        return Command(v, min(max(cmd.w, -w_max), w_max))


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Everything that defines one simulated rover.

    Attributes:
        rover: the rover model (lag, limits) of :mod:`neurotrack.rover`.
        physics_hz: physics step rate [Hz], in (0, 10000].
        start: initial pose (ENU) [m, m, rad].
        slip_factor: body speed / wheel speed, in (0, 1] (1 = no slip).
        sensor: the pose sensor model.
        seed: seed of the noise and loss generators.
        steering: car or skid (:class:`Steering`).
    """

    rover: RoverParams = field(default_factory=default_rover_params)
    physics_hz: float = 200.0
    start: Pose = field(default_factory=lambda: Pose(0.0, 0.0, 0.0))
    slip_factor: float = 1.0
    sensor: SensorModel = SensorModel()
    seed: int = 0
    steering: Steering = Steering()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.physics_hz) and 0.0 < self.physics_hz <= 10_000.0):
            raise ValueError(f"physics_hz must be within (0, 10000], got {self.physics_hz}")
        if not self.start.is_finite():
            raise ValueError(f"start pose must be finite, got {self.start}")
        if not 0.0 < self.slip_factor <= 1.0:
            raise ValueError(f"slip_factor must be within (0, 1], got {self.slip_factor}")


@dataclass(frozen=True, slots=True)
class Measurement:
    """A pose as the rover's sensor reports it (noise, bias, latency, glitches applied).

    Attributes:
        pose: measured pose (ENU) [m, m, rad].
        v: true forward speed at the sample time [m/s].
        w: true yaw rate at the sample time [rad/s], positive = left.
        sample_t_s: the simulated time the pose describes [s].
    """

    pose: Pose
    v: float
    w: float
    sample_t_s: float


@dataclass(frozen=True, slots=True)
class StepRecord:
    """One physics step, for the ground-truth log.

    Attributes:
        t_s: simulated time at the start of the step [s].
        state: true state at t_s (ENU, SI).
        command: the command applied over the step (before slip).
        mode: vehicle mode name.
        armed: vehicle armed.
    """

    t_s: float
    state: RoverState
    command: Command
    mode: str
    armed: bool


@dataclass(frozen=True, slots=True)
class _Sample:
    t_s: float
    state: RoverState
    noise: tuple[float, float, float]


class Plant:
    """One simulated rover. Single-threaded: use it from one event loop.

    Args:
        config: the rover and its sensor.
        faults: scripted faults (none by default).
        boot_mode: the mode the vehicle boots (and reboots) into.
        armed: whether it starts armed (a CAN rover without an autopilot is).

    Raises:
        ValueError: unknown boot mode.
    """

    def __init__(
        self,
        config: PlantConfig,
        faults: FaultSchedule | None = None,
        boot_mode: str = "MANUAL",
        armed: bool = False,
    ) -> None:
        _check_mode(boot_mode)
        self.config = config
        self.faults = faults if faults is not None else FaultSchedule()
        self.boot_mode = boot_mode
        self.dt_s = 1.0 / config.physics_hz
        start = config.start
        self._state = RoverState(start.x, start.y, wrap_angle(start.theta), 0.0, 0.0)
        self._k = 0
        self._demand = STOP
        self._pending: list[tuple[float, int, Command, float]] = []
        self._expiry_s = math.inf
        self._seq = 0
        noise_seed, link_seed = np.random.SeedSequence(config.seed).spawn(2)
        self._noise_rng = np.random.default_rng(noise_seed)
        self._link_rng = np.random.default_rng(link_seed)
        self._noise_block = self._noise_rng.standard_normal((_NOISE_BLOCK, 3)).tolist()
        self._noise_i = 0
        max_latency_s = config.sensor.latency_s + self.faults.max_extra_latency_s()
        # Enough history for the sensor latency plus HISTORY_S of look-back, so an
        # endpoint that wakes late (accelerated time) can still report past instants.
        window_s = max_latency_s + HISTORY_S
        self._history: deque[_Sample] = deque(maxlen=int(window_s / self.dt_s) + 3)
        self._history.append(_Sample(0.0, self._state, self._next_noise()))
        self._next_event = 0
        self._has_slip = any(f.kind == "wheel_slip" for f in self.faults.faults)
        self._is_car = config.steering.kind == CAR
        self._listeners: list[Callable[[StepRecord], None]] = []
        self._mode = boot_mode
        self._armed = armed
        self.boot_count = 0
        self.boot_t_s = 0.0
        self._down_until_s = -math.inf
        self.mode_changes = 0  # counts every stop by mode/arm change or reboot (endpoints watch it)
        self.end_s = math.inf  # the physics never steps past this time [s] (end of a run)

    # -- time and truth -------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Simulated time of the latest computed state [s]."""
        return self._k * self.dt_s

    @property
    def step_count(self) -> int:
        """Physics steps computed so far."""
        return self._k

    @property
    def state(self) -> RoverState:
        """The true state at :attr:`t_s` (ENU, SI)."""
        return self._state

    @property
    def demand(self) -> Command:
        """The latest command in force (before arming gate and slip)."""
        return self._demand

    def add_listener(self, listener: Callable[[StepRecord], None]) -> None:
        """Call ``listener`` once per physics step (the ground-truth log)."""
        self._listeners.append(listener)

    def active_faults(self, t_s: float | None = None) -> tuple[Fault, ...]:
        """Lasting faults in force at ``t_s`` (default: the plant's time)."""
        return self.faults.active(self.t_s if t_s is None else t_s)

    # -- vehicle state ----------------------------------------------------------

    @property
    def mode(self) -> str:
        """Current mode name (one of ``neurotrack.link.ardupilot.VEHICLE_MODES``)."""
        return self._mode

    @property
    def armed(self) -> bool:
        """True while armed."""
        return self._armed

    def set_mode(self, mode: str) -> None:
        """Switch mode; a change stops the rover (pending commands are dropped).

        Raises:
            ValueError: unknown mode name.
        """
        _check_mode(mode)
        if mode != self._mode:
            self._mode = mode
            self._stop_all()

    def set_armed(self, armed: bool) -> None:
        """Arm or disarm; a change stops the rover."""
        if armed != self._armed:
            self._armed = armed
            self._stop_all()

    @property
    def down_until_s(self) -> float:
        """End of the current (or last) reboot's silent time [s]; -inf if never rebooted."""
        return self._down_until_s

    def is_down(self, t_s: float) -> bool:
        """True while the vehicle is rebooting (silent, deaf, motors off)."""
        return t_s < self._down_until_s

    def _stop_all(self) -> None:
        self._demand = STOP
        self._expiry_s = math.inf
        self._pending.clear()
        self.mode_changes += 1

    def reboot(self, t_s: float, downtime_s: float) -> None:
        """Reboot the vehicle at ``t_s`` (a command, or a scripted fault): disarmed, in
        its boot mode, silent for ``downtime_s`` [s], its boot clock restarting."""
        self._mode = self.boot_mode
        self._armed = False
        self._stop_all()
        self.boot_count += 1
        self.boot_t_s = t_s
        self._down_until_s = t_s + downtime_s

    def _reboot(self, fault: Fault) -> None:
        self.reboot(fault.at_s, fault.downtime_s)

    # -- commands and physics ---------------------------------------------------

    def command(self, cmd: Command, t_s: float, hold_s: float | None = None) -> None:
        """Set the wheels' command from simulated time ``t_s`` [s] on.

        Args:
            cmd: the command (ENU: v forward [m/s], w positive left [rad/s]).
            t_s: when it takes effect [s]: from the first step starting at or after it.
            hold_s: if given, the rover stops by itself unless another command
                takes effect within ``hold_s`` [s] of this one (a setpoint timeout).

        Raises:
            ValueError: non-finite command, time or hold.
        """
        if not (cmd.is_finite() and math.isfinite(t_s)):
            raise ValueError(f"refusing a non-finite command {cmd} at t={t_s}")
        if hold_s is not None and not (math.isfinite(hold_s) and hold_s > 0.0):
            raise ValueError(f"hold_s must be a finite number > 0, got {hold_s}")
        self._seq += 1
        expiry = math.inf if hold_s is None else t_s + hold_s
        bisect.insort(self._pending, (t_s, self._seq, cmd, expiry))

    def advance_to(self, t_s: float) -> int:
        """Compute the steps that start before ``t_s`` and :attr:`end_s` [s]; returns how many."""
        target = math.floor(min(t_s, self.end_s) / self.dt_s + _EPS_S)
        done = 0
        while self._k < target:
            self.step()
            done += 1
        return done

    def step(self) -> None:
        """Advance the physics by one fixed step."""
        t = self._k * self.dt_s
        self._apply_events(t)
        pending = self._pending
        while pending and pending[0][0] <= t + _EPS_S:
            _, _, self._demand, self._expiry_s = pending.pop(0)
        if t > self._expiry_s + _EPS_S:
            self._demand = STOP
            self._expiry_s = math.inf
        applied = self._demand if self._armed and not self.is_down(t) else STOP
        if self._listeners:
            record = StepRecord(t, self._state, applied, self._mode, self._armed)
            for listener in self._listeners:
                listener(record)
        slip = self.config.slip_factor
        if self._has_slip:
            slip *= self.faults.slip_factor(t)
        wheels = applied if slip == 1.0 else Command(applied.v * slip, applied.w * slip)
        if self._is_car:
            wheels = self.config.steering.drive(wheels, self._state, self.config.rover.lag_k,
                                                self.dt_s)
        self._state = step_rover(self.config.rover, self._state, wheels, self.dt_s)
        self._k += 1
        self._history.append(_Sample(self._k * self.dt_s, self._state, self._next_noise()))

    def _apply_events(self, t: float) -> None:
        events = self.faults.events
        while self._next_event < len(events) and events[self._next_event].at_s <= t + _EPS_S:
            event = events[self._next_event]
            self._next_event += 1
            if event.kind == "reboot":
                self._reboot(event)
            elif event.kind == "mode_change":
                self.set_mode(event.mode)

    def _next_noise(self) -> tuple[float, float, float]:
        if self._noise_i == _NOISE_BLOCK:
            self._noise_block = self._noise_rng.standard_normal((_NOISE_BLOCK, 3)).tolist()
            self._noise_i = 0
        n = self._noise_block[self._noise_i]
        self._noise_i += 1
        return n[0], n[1], n[2]

    # -- what the endpoints read -------------------------------------------------

    def measure(self, t_s: float) -> Measurement | None:
        """The pose the sensor reports at ``t_s`` [s]; None while no pose can leave.

        Advances the physics to ``t_s`` first. ``t_s`` may lie up to
        :data:`HISTORY_S` before the plant's time (an endpoint catching up on
        instants it woke too late for). Returns None during a pose_dropout fault
        or a reboot.
        """
        self.advance_to(t_s)
        if self.is_down(t_s) or self.faults.pose_dropout(t_s):
            return None
        sensor = self.config.sensor
        sample = self._sample_at(t_s - sensor.latency_s - self.faults.extra_latency_s(t_s))
        dx, dy, dth = self.faults.pose_offset(sample.t_s)
        s = sample.state
        n0, n1, n2 = sample.noise
        pose = Pose(
            s.x + sensor.position_sigma_m * n0 + dx,
            s.y + sensor.position_sigma_m * n1 + dy,
            wrap_angle(s.theta + sensor.heading_bias_rad + sensor.heading_sigma_rad * n2 + dth),
        )
        return Measurement(pose, s.v, s.w, sample.t_s)

    def _sample_at(self, t_s: float) -> _Sample:
        """The newest stored sample at or before ``t_s`` (the oldest if none)."""
        target = math.floor(t_s / self.dt_s + _EPS_S)
        back = min(max(self._k - target, 0), len(self._history) - 1)
        return self._history[-1 - back]

    def drop_message(self, t_s: float) -> bool:
        """Draw whether one message at ``t_s`` is lost (sensor loss or a burst_loss fault)."""
        p = max(self.config.sensor.loss_probability, self.faults.loss_probability(t_s))
        return p > 0.0 and float(self._link_rng.random()) < p

    def corrupt_frame(self, t_s: float) -> bool:
        """Draw whether one outgoing frame at ``t_s`` is corrupted (corrupt_frames fault)."""
        p = self.faults.corrupt_probability(t_s)
        return p > 0.0 and float(self._link_rng.random()) < p

    def random_byte_index(self, length: int) -> int:
        """A seeded index in [0, length) (which byte a corruption flips)."""
        return int(self._link_rng.integers(0, length))


def _check_mode(mode: str) -> None:
    if mode not in VEHICLE_MODES:
        raise ValueError(f"unknown mode {mode!r}; valid modes: {', '.join(VEHICLE_MODES)}")
