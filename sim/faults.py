"""Scripted fault injection: what goes wrong, and when, in simulated seconds.

A fault file is YAML with one key, ``faults``, a list of entries. Each entry
names its fault with ``fault`` and gives its start ``at_s`` (simulated seconds
since the simulator started) and, for faults that last, ``duration_s``::

    faults:
      - {fault: pose_dropout,   at_s: 5.0,  duration_s: 2.0}
      - {fault: pose_freeze,    at_s: 6.0,  duration_s: 4.0}
      - {fault: burst_loss,     at_s: 8.0,  duration_s: 1.0, probability: 0.8}
      - {fault: latency_spike,  at_s: 10.0, duration_s: 3.0, latency_s: 0.4}
      - {fault: pose_jump,      at_s: 12.0, dx_m: 3.0, dy_m: -1.0, dtheta_rad: 0.0, duration_s: 1.0}
      - {fault: wheel_slip,     at_s: 14.0, duration_s: 4.0, factor: 0.6}
      - {fault: corrupt_frames, at_s: 16.0, duration_s: 1.0, probability: 0.5}
      - {fault: mode_change,    at_s: 20.0, mode: MANUAL}
      - {fault: reboot,         at_s: 25.0, downtime_s: 2.0}

What each one does (the plant and the endpoints read this schedule):

pose_dropout    no pose leaves the rover (MAVLink pose messages / CAN pose frames)
pose_freeze     the pose stream freezes: the same pose messages keep coming, with the
                time_boot_ms (MAVLink) or rolling counter (CAN) of the moment it froze,
                while the rover moves on (a stuck estimator, a bridge replaying its
                last frame)
burst_loss      every message, both directions, is lost with ``probability`` (default 1)
latency_spike   ``latency_s`` is added to the sensor latency
pose_jump       the *measured* pose is offset by (dx_m, dy_m) ENU and dtheta_rad, a
                GPS glitch; ``duration_s`` omitted = the offset stays
wheel_slip      the body moves at ``factor`` (0, 1] of what the wheels are driven at
corrupt_frames  outgoing frames are corrupted (bad CRC) with ``probability`` (default 1)
mode_change     the pilot switches the vehicle to ``mode`` (default MANUAL)
reboot          the vehicle reboots: silent for ``downtime_s`` (default 2), then back
                disarmed in its boot mode, stream rates at default, arm-refusal again;
                the rover stays where it is

Unknown fault names, unknown or missing parameters and bad values are errors
that name the entry index, its line, the key and the reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from neurotrack.link.ardupilot import SELECTABLE_MODES
from neurotrack.link.inputs import (
    SIM_FILE_BYTES,
    InputError,
    SafeLoader,
    clip,
    load_yaml,
    read_text_bounded,
)


class FaultFileError(ValueError):
    """A fault file that cannot be used; the message names what is wrong and where."""


@dataclass(frozen=True, slots=True)
class Fault:
    """One scheduled fault.

    Attributes:
        kind: the fault's name (one of :data:`FAULT_KINDS`).
        at_s: start time [s, simulated].
        duration_s: how long it lasts [s]; 0 for instantaneous events,
            ``math.inf`` for a pose_jump that stays.
        probability: burst_loss / corrupt_frames probability per message, in [0, 1].
        latency_s: latency_spike's extra latency [s].
        dx_m, dy_m, dtheta_rad: pose_jump offset (ENU) [m, m, rad].
        factor: wheel_slip factor in (0, 1].
        mode: mode_change target mode name.
        downtime_s: reboot's silent time [s].
    """

    kind: str
    at_s: float
    duration_s: float = 0.0
    probability: float = 1.0
    latency_s: float = 0.0
    dx_m: float = 0.0
    dy_m: float = 0.0
    dtheta_rad: float = 0.0
    factor: float = 1.0
    mode: str = "MANUAL"
    downtime_s: float = 2.0

    def active(self, t_s: float) -> bool:
        """True while the fault is in force at simulated time ``t_s`` [s]."""
        return self.at_s <= t_s < self.at_s + self.duration_s


# fault -> (required keys, optional keys) besides "fault" and "at_s"
_SCHEMA: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "pose_dropout": (frozenset({"duration_s"}), frozenset()),
    "pose_freeze": (frozenset({"duration_s"}), frozenset()),
    "burst_loss": (frozenset({"duration_s"}), frozenset({"probability"})),
    "latency_spike": (frozenset({"duration_s", "latency_s"}), frozenset()),
    "pose_jump": (frozenset(), frozenset({"dx_m", "dy_m", "dtheta_rad", "duration_s"})),
    "wheel_slip": (frozenset({"duration_s", "factor"}), frozenset()),
    "corrupt_frames": (frozenset({"duration_s"}), frozenset({"probability"})),
    "mode_change": (frozenset(), frozenset({"mode"})),
    "reboot": (frozenset(), frozenset({"downtime_s"})),
}
FAULT_KINDS: tuple[str, ...] = tuple(sorted(_SCHEMA))
EVENT_KINDS = frozenset({"mode_change", "reboot"})


class FaultSchedule:
    """The faults of one run, queried by time.

    Args:
        faults: the scheduled faults (any order).
    """

    def __init__(self, faults: tuple[Fault, ...] = ()) -> None:
        self.faults = tuple(sorted(faults, key=lambda f: f.at_s))
        self._windows = tuple(f for f in self.faults if f.kind not in EVENT_KINDS)
        self.events = tuple(f for f in self.faults if f.kind in EVENT_KINDS)

    def active(self, t_s: float) -> tuple[Fault, ...]:
        """The lasting faults in force at ``t_s`` [s]."""
        return tuple(f for f in self._windows if f.active(t_s))

    def _of(self, kind: str, t_s: float) -> list[Fault]:
        return [f for f in self._windows if f.kind == kind and f.active(t_s)]

    def pose_dropout(self, t_s: float) -> bool:
        """True while no pose may leave the rover."""
        return bool(self._of("pose_dropout", t_s))

    def pose_freeze(self, t_s: float) -> bool:
        """True while the pose stream repeats the pose of the moment it froze."""
        return bool(self._of("pose_freeze", t_s))

    def loss_probability(self, t_s: float) -> float:
        """The burst-loss probability in force (0 when none)."""
        return max((f.probability for f in self._of("burst_loss", t_s)), default=0.0)

    def corrupt_probability(self, t_s: float) -> float:
        """The frame-corruption probability in force (0 when none)."""
        return max((f.probability for f in self._of("corrupt_frames", t_s)), default=0.0)

    def extra_latency_s(self, t_s: float) -> float:
        """Latency added to the sensor's own [s]."""
        return sum(f.latency_s for f in self._of("latency_spike", t_s))

    def max_extra_latency_s(self) -> float:
        """The largest extra latency any moment of this schedule can see [s]."""
        return sum(f.latency_s for f in self._windows if f.kind == "latency_spike")

    def pose_offset(self, t_s: float) -> tuple[float, float, float]:
        """The GPS-glitch offset (dx [m], dy [m], dtheta [rad]) in force."""
        jumps = self._of("pose_jump", t_s)
        return (
            sum(f.dx_m for f in jumps),
            sum(f.dy_m for f in jumps),
            sum(f.dtheta_rad for f in jumps),
        )

    def slip_factor(self, t_s: float) -> float:
        """The product of the wheel-slip factors in force (1 = no slip)."""
        return math.prod(f.factor for f in self._of("wheel_slip", t_s))

    def events_in(self, after_s: float, until_s: float) -> tuple[Fault, ...]:
        """Instantaneous events (mode_change, reboot) with after_s < at_s <= until_s."""
        return tuple(f for f in self.events if after_s < f.at_s <= until_s)

    @classmethod
    def load(cls, path: str | Path) -> FaultSchedule:
        """Read a fault file (format in the module docstring).

        Raises:
            FaultFileError: unreadable file, bad YAML, unknown fault or bad entry.
        """
        try:
            text = read_text_bounded(path, SIM_FILE_BYTES, "fault file")
        except InputError as exc:
            raise FaultFileError(str(exc)) from None
        return cls.parse(text, source=str(path))

    @classmethod
    def parse(cls, text: str, source: str = "<faults>") -> FaultSchedule:
        """Parse fault-file text; ``source`` names it in errors."""
        try:
            data = load_yaml(text, source)  # depth and aliases checked first
            root = yaml.compose(text, Loader=SafeLoader)
        except InputError as exc:
            raise FaultFileError(str(exc)) from None
        except yaml.YAMLError as exc:
            raise FaultFileError(f"{source}: not valid YAML: {clip(str(exc))}") from exc
        if data is None:
            return cls(())
        if not isinstance(data, dict) or set(data) != {"faults"}:
            raise FaultFileError(f"{source}: expected a mapping with exactly one key 'faults'")
        entries = data["faults"]
        if entries is None:
            return cls(())
        if not isinstance(entries, list):
            raise FaultFileError(f"{source}: 'faults' must be a list of entries")
        lines = _entry_lines(root)
        faults = []
        for index, entry in enumerate(entries):
            where = f"{source}: faults[{index}] (line {lines[index]})"
            faults.append(_parse_entry(entry, where))
        return cls(tuple(faults))


def _entry_lines(root: yaml.Node | None) -> list[int]:
    """1-based line of each entry of the 'faults' list (for error messages)."""
    if isinstance(root, yaml.MappingNode):
        for key, value in root.value:
            if key.value == "faults" and isinstance(value, yaml.SequenceNode):
                return [item.start_mark.line + 1 for item in value.value]
    return []


def _number(entry: Mapping[str, Any], key: str, where: str) -> float:
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FaultFileError(f"{where}: '{key}' must be a finite number, got {value!r}")
    return float(value)


def _parse_entry(entry: object, where: str) -> Fault:
    if not isinstance(entry, dict):
        raise FaultFileError(f"{where}: an entry must be a mapping, got {entry!r}")
    kind = entry.get("fault")
    if kind not in _SCHEMA:
        raise FaultFileError(
            f"{where}: unknown fault {kind!r}; valid faults: {', '.join(FAULT_KINDS)}"
        )
    required, optional = _SCHEMA[kind]
    missing = sorted((required | {"at_s"}) - set(entry))
    if missing:
        raise FaultFileError(f"{where}: fault {kind!r} needs {', '.join(missing)}")
    unknown = sorted(set(entry) - required - optional - {"fault", "at_s"})
    if unknown:
        valid = ", ".join(sorted(required | optional | {"at_s"}))
        raise FaultFileError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: {valid}")
    values: dict[str, Any] = {"kind": kind}
    for key in entry:
        if key in {"fault", "mode"}:
            continue
        values[key] = _number(entry, key, where)
    if "mode" in entry:
        values["mode"] = _mode(entry["mode"], where)
    if kind == "pose_jump" and "duration_s" not in entry:
        values["duration_s"] = math.inf
    fault = Fault(**values)
    _check_ranges(fault, where)
    return fault


def _mode(value: object, where: str) -> str:
    name = str(value).upper()
    if name not in SELECTABLE_MODES:
        valid = ", ".join(SELECTABLE_MODES)
        raise FaultFileError(f"{where}: unknown mode {value!r}; valid modes: {valid}")
    return name


def _check_ranges(fault: Fault, where: str) -> None:
    checks = [
        (fault.at_s >= 0.0, "at_s", fault.at_s, "must be >= 0"),
        (fault.duration_s > 0.0 or fault.kind in EVENT_KINDS, "duration_s", fault.duration_s,
         "must be > 0"),
        (0.0 <= fault.probability <= 1.0, "probability", fault.probability,
         "must be within [0, 1]"),
        (0.0 <= fault.latency_s <= 10.0, "latency_s", fault.latency_s, "must be within [0, 10]"),
        (0.0 < fault.factor <= 1.0, "factor", fault.factor, "must be within (0, 1]"),
        (0.0 <= fault.downtime_s <= 60.0, "downtime_s", fault.downtime_s,
         "must be within [0, 60]"),
    ]
    for ok, key, value, reason in checks:
        if not ok:
            raise FaultFileError(f"{where}: '{key}' {reason}, got {value}")
