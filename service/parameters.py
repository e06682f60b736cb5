"""Tunable settings as MAVLink parameters: short names, units, validation, persistence.

A ground station's parameter editor shows the daemon's controller gains, rover
limits and path settings under short names (MAVLink param ids are at most 16
characters), each standing for one or two keys of the configuration file:

* ``CTRL_*``  the configured tracker's gains (only that tracker's; changing the
  tracker type is a configuration change, not a tuning one);
* ``LIM_*``   the rover's limits (``limits``): every command is clamped to them;
* ``PATH_*``  how waypoints become a path (``path``).

A value set is checked exactly as the configuration file is (:func:`config_with`:
types, ranges, the tracker's own gain checks, the cross checks such as
``path.cruise_speed_mps <= limits.max_speed_mps``); a refused one names the key and
the rule and changes nothing. Accepted values are kept in
``<state-dir>/params.json`` (written atomically: a temporary file, fsync, rename,
fsync of the folder) and laid over the configuration file at every start-up
(:func:`load_saved`), where they are checked again: a file that is not ours, not
JSON, or holds a value the configuration now refuses stops start-up with a
:class:`ConfigError` naming the file and the key (delete the file, or set the value
again, to go back to the configuration file's values).

When a change takes effect is the daemon's (``Param.applies``): limits at once
(between ticks), path settings for the path being driven at once (the daemon takes
its own mission over from the rover's position, as for a new mission) and for every
later one, controller gains only while the daemon is not tracking.
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from neurotrack.controllers import make_tracker, tracker_gains

from .config import Config, config_with
from .errors import ConfigError

__all__ = [
    "FORMAT_VERSION", "Param", "ParamRefusedError", "ParamTable", "load_saved", "params_for",
    "params_path", "save_changes", "shortest_float32",
]

FORMAT_VERSION = 1
MAX_ID_LEN = 16  # MAVLink param_id

APPLY_NOW = "now"  # between two ticks
APPLY_PATH = "path"  # the path being driven is rebuilt from the rover, and every later one
APPLY_NOT_TRACKING = "not tracking"  # held back while the daemon is tracking


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter.

    Attributes:
        name: the MAVLink param id (at most 16 characters).
        keys: the configuration keys it sets (dotted), all to the same value.
        unit: its unit, as the docs and the description say it.
        description: one line for people.
        applies: when a change takes effect (``now``, ``path``, ``not tracking``).
        none_value: the value that stands for a configuration ``null`` (None: none).
    """

    name: str
    keys: tuple[str, ...]
    unit: str
    description: str
    applies: str
    none_value: float | None = None

    @property
    def section(self) -> str:
        """The configuration section of its keys."""
        return self.keys[0].split(".", 1)[0]


_LIMITS = (
    ("LIM_SPEED", "limits.max_speed_mps", "m/s", "top speed; every speed command is clamped"),
    ("LIM_ACCEL", "limits.max_accel_mps2", "m/s^2", "largest change of the speed command"),
    ("LIM_YAW_RATE", "limits.max_yaw_rate_rad_s", "rad/s", "top turn rate command"),
    ("LIM_YAW_ACC", "limits.max_yaw_accel_rad_s2", "rad/s^2", "largest change of the turn rate"),
    ("LIM_SPD_LAG", "limits.speed_lag_s", "s",
     "how long the speed trails the command; stops lead by it; 0: none"),
)
_PATH = (
    ("PATH_CRUISE", "path.cruise_speed_mps", "m/s", "speed on straight legs"),
    ("PATH_ACCEL", "path.max_accel_mps2", "m/s^2", "acceleration along the path"),
    ("PATH_LAT_ACC", "path.max_lateral_accel_mps2", "m/s^2", "lateral acceleration in turns"),
    ("PATH_YAW_RATE", "path.max_yaw_rate_rad_s", "rad/s", "turn rate along the path"),
    ("PATH_TURN_R", "path.turn_radius_m", "m", "corner radius; 0: the tightest the limits allow"),
    ("PATH_SWERVE", "path.swerve_yaw_rate_rad_s", "rad/s",
     "yaw rate of the swerve that puts a corner through its waypoint; 0: round it"),
    ("PATH_SKID_R", "path.skid_turn_radius_m", "m",
     "corner radius for a skid (it turns in place); 0: PATH_TURN_R"),
    ("PATH_TAU", "path.start_tau_s", "s", "time constant of the start-up ramp; 0: none"),
    ("PATH_ARRIVE", "path.arrival_tolerance_m", "m", "a waypoint is reached within this"),
    ("PATH_LEAD", "path.max_lead_m", "m", "how far the reference may run ahead"),
)
#: The tracker gains' parameter names, units and descriptions.
_GAINS: dict[str, tuple[str, str, str]] = {
    "a": ("CTRL_A", "1/s", "A, the speed neuron's decay rate"),
    "k2": ("CTRL_K2", "1/m^2", "k2, lateral error gain (w += k2 vd eL)"),
    "k3": ("CTRL_K3", "1/m", "k3, heading error gain (w += k3 vd sin eth)"),
    "a_w": ("CTRL_AW", "1/s", "Aw, the turn neuron's rate"),
    "b_w": ("CTRL_BW", "rad/s", "Bw, the turn neuron's bound on |w - wd|"),
    "c1": ("CTRL_C1", "1/s", "c1, along-track gain (eq 26)"),
    "c2": ("CTRL_C2", "1/m^2", "c2, lateral gain (eq 26)"),
    "c3": ("CTRL_C3", "1/m", "c3, heading gain (eq 26)"),
    "lookahead_m": ("CTRL_LOOKAHEAD", "m", "pure pursuit look-ahead distance"),
    "tau_s": ("CTRL_TAU", "s", "time constant of the tracker's start-up ramp"),
}
#: Gains the tracker requires to be equal set together, by one parameter.
_TIED = {("b", "d"): ("CTRL_BD", "m/s", "B = D, the speed neuron's bounds (kept equal)")}


class ParamRefusedError(ValueError):
    """A value a parameter cannot take; the message names the key and the rule."""


class ParamTable:
    """The parameters of one configuration, in a fixed order (their index).

    Args:
        config: the configuration they are read from (the tracker type decides which
            ``CTRL_*`` exist).
    """

    def __init__(self, config: Config) -> None:
        self.params = params_for(config.controller.type)
        self._by_name = {p.name: p for p in self.params}

    def __len__(self) -> int:
        return len(self.params)

    def find(self, name: str) -> Param | None:
        """The parameter called ``name`` (None if there is none)."""
        return self._by_name.get(name)

    def index(self, name: str) -> int:
        """Its position in :attr:`params` (the PARAM_VALUE param_index)."""
        return self.params.index(self._by_name[name])

    def value(self, config: Config, param: Param) -> float:
        """What ``param`` is in ``config`` (as a float; ``none_value`` for a null)."""
        section, key = param.keys[0].split(".", 1)
        if section == "controller":
            return _gains_of(config)[key]
        raw = getattr(getattr(config, section), key)
        if raw is None:
            assert param.none_value is not None
            return param.none_value
        return float(raw)

    def values(self, config: Config) -> list[tuple[Param, float]]:
        """Every parameter with its value, in index order."""
        return [(p, self.value(config, p)) for p in self.params]

    def changes(self, param: Param, value: float) -> dict[str, object]:
        """The configuration changes that setting ``param`` to ``value`` stands for.

        The value is taken as float32 (what the wire carries) and kept as the shortest
        decimal with that float32 (0.8, not 0.800000011920929).

        Raises:
            ParamRefusedError: the value is not a finite number.
        """
        if not math.isfinite(value):
            raise ParamRefusedError(f"{param.name}: must be a finite number, got {value}")
        clean = shortest_float32(value)
        target: object = None if param.none_value is not None and clean == param.none_value \
            else clean
        return dict.fromkeys(param.keys, target)

    def apply(self, config: Config, param: Param, value: float) -> Config:
        """``config`` with ``param`` set to ``value``, validated as the config file is.

        Raises:
            ParamRefusedError: the value is refused; the message names the key and rule.
        """
        changes = self.changes(param, value)
        try:
            return config_with(config, changes)
        except ConfigError as exc:
            problems = "; ".join(str(p) for p in exc.problems)
            raise ParamRefusedError(f"{param.name} = {value:g}: {problems}") from None


def params_for(kind: str) -> tuple[Param, ...]:
    """The parameters of a configuration whose tracker is ``kind``, in index order."""
    params = [Param(name, (key,), unit, what, APPLY_NOW) for name, key, unit, what in _LIMITS]
    for name, key, unit, what in _PATH:
        none_value = 0.0 if key in ("path.turn_radius_m", "path.skid_turn_radius_m") else None
        params.append(Param(name, (key,), unit, what, APPLY_PATH, none_value))
    gains = tracker_gains(kind)
    for tied, (name, unit, what) in _TIED.items():
        if set(tied) <= set(gains):
            params.append(Param(name, tuple(f"controller.{g}" for g in tied), unit, what,
                                APPLY_NOT_TRACKING))
    for gain in gains:
        if any(gain in tied for tied in _TIED):
            continue
        name, unit, what = _GAINS.get(gain, (f"CTRL_{gain.upper()}"[:MAX_ID_LEN], "-", gain))
        params.append(Param(name, (f"controller.{gain}",), unit, what, APPLY_NOT_TRACKING))
    assert all(len(p.name) <= MAX_ID_LEN for p in params)
    return tuple(params)


def _gains_of(config: Config) -> dict[str, float]:
    """Every gain of the configured tracker, defaults included."""
    tracker = make_tracker(config.controller.type, **config.controller.gains_dict())
    params: Any = getattr(tracker, "params")  # noqa: B009 - trackers keep their frozen params
    return {name: float(getattr(params, name)) for name in tracker_gains(config.controller.type)}


def shortest_float32(value: float) -> float:
    """The shortest decimal that is the same float32 as ``value`` (0.8 for 0.80000001)."""
    target = struct.pack("<f", value)
    for digits in range(1, 10):
        candidate = float(f"{value:.{digits}g}")
        if struct.pack("<f", candidate) == target:
            return candidate
    return float(struct.unpack("<f", target)[0])


# --------------------------------------------------------------------- persistence


def params_path(config: Config) -> Path:
    """Where accepted parameter values are kept."""
    return config.storage.state_dir / "params.json"


def load_saved(config: Config) -> tuple[Config, dict[str, object]]:
    """``config`` with the saved parameter values laid over it; and those values.

    No file: ``config`` unchanged. The values are checked exactly as the configuration
    file is.

    Raises:
        ConfigError: the file cannot be read, is not ours, or a value in it is refused
            (naming the file and the key; delete it to use the configuration file's
            values).
    """
    path = params_path(config)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return config, {}
    except (OSError, UnicodeDecodeError) as exc:
        raise _bad(path, f"cannot read it: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _bad(path, f"not valid JSON ({exc})") from None
    if not (isinstance(data, dict) and data.get("format") == FORMAT_VERSION
            and isinstance(data.get("values"), dict)):
        raise _bad(path, f'not a parameter file (expected {{"format": {FORMAT_VERSION}, '
                         '"values": {...}})')
    values: dict[str, object] = data["values"]
    try:
        return config_with(config, values, str(path)), values
    except ConfigError as exc:
        raise ConfigError([*exc.problems], str(path)) from None


def _bad(path: Path, why: str) -> ConfigError:
    return ConfigError.single("", f"{why}; delete it to use the configuration file's values",
                              str(path))


def save_changes(path: Path, values: Mapping[str, object]) -> None:
    """Write ``values`` (dotted key -> value) as the parameter file, atomically.

    Raises:
        OSError: the file could not be written (the old one is then unchanged).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = path.with_name(path.name + ".tmp")
    body = json.dumps({"format": FORMAT_VERSION, "values": dict(sorted(values.items()))},
                      indent=2) + "\n"
    with temp.open("w", encoding="utf-8") as f:
        f.write(body)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
