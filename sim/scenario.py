"""Scenario files for ``neurotrack simulate``: the schema, checked, and what it builds.

A file holds one scenario (a mapping) or a list of them::

    name: straight          # required, text
    dt: 0.01                # control period [s], > 0
    duration: 10            # run length [s], > 0
    start: [0, 3.2, 0]      # robot x [m], y [m], theta [rad] (ENU), at rest
    reference:              # one of three types
      type: line            #   start: [x, y, theta]; speed [m/s]
      start: [0, 5, 0]
      speed: 1.0
      # type: circle        #   center: [x, y]; radius; speed; start_angle [rad] = 0;
      #                     #   direction: ccw | cw (= ccw)
      #                     #   or instead: start_pose: [x, y, theta]; yaw_rate [rad/s]
      #                     #   (the circle a cart leaving that pose at (speed, yaw_rate) traces)
      # type: waypoints     #   points: [[x, y], ...]; speed (cruise) [m/s]; optional
      #                     #   max_accel, max_lateral_accel, max_yaw_rate, turn_radius,
      #                     #   start_tau, arrival_tolerance (see neurotrack.waypoints)
    controller: {type: neural, A: 5, B: 3, D: 3, k2: 5, k3: 2, tau: 0.5}
      # or {type: neural_bounded, A, B, D, k2, k3, Aw, Bw, tau} (a turn neuron, |w - wd| <= Bw)
      # or {type: backstepping, c1, c2, c3, tau} or {type: pure_pursuit, lookahead, tau}
      # omitted gains take the tracker's defaults
    rover: {ideal: true}    # optional (default ideal); or lag_k [1/s], max_speed [m/s],
                            # max_accel [m/s^2], max_yaw_rate [rad/s], max_yaw_accel [rad/s^2]
    governor: {max_lead: 2.0, slow_lead: 1.0}   # optional, waypoints only [m]
    settle_band: 0.05       # optional: settling band of the position error [m]

Every problem is reported, each naming its dotted key and the reason; a key not in
the schema (a typo) is an error, never silently ignored.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

from neurotrack.controllers import Tracker, make_tracker
from neurotrack.geometry import Pose
from neurotrack.link.inputs import SIM_FILE_BYTES, InputError, load_yaml, read_text_bounded
from neurotrack.reference import CircleReference, LineReference, Reference
from neurotrack.rover import RoverLimits, RoverParams
from neurotrack.waypoints import PathLimits, WaypointPath

# yaml key -> tracker gain name, per controller type
CONTROLLER_KEYS: dict[str, dict[str, str]] = {
    "neural": {"A": "a", "B": "b", "D": "d", "k2": "k2", "k3": "k3", "tau": "tau_s"},
    "neural_bounded": {"A": "a", "B": "b", "D": "d", "k2": "k2", "k3": "k3", "Aw": "a_w",
                       "Bw": "b_w", "tau": "tau_s"},
    "backstepping": {"c1": "c1", "c2": "c2", "c3": "c3", "tau": "tau_s"},
    "pure_pursuit": {"lookahead": "lookahead_m", "tau": "tau_s"},
}
_WAYPOINT_LIMITS = {
    "max_accel": "max_accel_mps2",
    "max_lateral_accel": "max_lateral_accel_mps2",
    "max_yaw_rate": "max_yaw_rate_rad_s",
    "turn_radius": "turn_radius_m",
    "start_tau": "start_tau_s",
    "arrival_tolerance": "arrival_tolerance_m",
}
_ROVER_LIMITS = {
    "max_speed": "max_speed_mps",
    "max_accel": "max_accel_mps2",
    "max_yaw_rate": "max_yaw_rate_rad_s",
    "max_yaw_accel": "max_yaw_accel_rad_s2",
}


_T = TypeVar("_T")


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message lists every problem."""


@dataclass(frozen=True, slots=True)
class GovernorSpec:
    """Reference-governor settings: max_lead_m [m], slow_lead_m [m] (None = half)."""

    max_lead_m: float
    slow_lead_m: float | None


@dataclass(frozen=True, slots=True)
class Scenario:
    """One checked scenario, ready to run."""

    name: str
    dt_s: float
    duration_s: float
    start: Pose
    reference: Reference
    controller: str
    gains: tuple[tuple[str, float], ...]
    rover: RoverParams
    governor: GovernorSpec | None = None
    settle_band_m: float = 0.05

    def make_tracker(self) -> Tracker:
        """A fresh tracker with this scenario's gains."""
        return make_tracker(self.controller, **dict(self.gains))


class _Fields:
    """Reads one mapping, collecting problems as 'dotted.key: reason'."""

    def __init__(self, data: object, where: str, errors: list[str]) -> None:
        self.where = where
        self.errors = errors
        self.used: set[str] = set()
        self.ok = isinstance(data, Mapping)
        self.data: Mapping[Any, Any] = data if isinstance(data, Mapping) else {}
        if not self.ok:
            errors.append(f"{where or 'scenario'}: must be a mapping, got {_kind(data)}")

    def key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def raw(self, key: str, required: bool) -> object | None:
        self.used.add(key)
        if key not in self.data:
            if required and self.ok:
                self.errors.append(f"{self.key(key)}: missing (required)")
            return None
        value: object = self.data[key]
        return value

    def number(
        self, key: str, *, required: bool = True, low: float | None = None,
        strict: bool = True,
    ) -> float | None:
        value = self.raw(key, required)
        if value is None:
            return None
        out = _number(value)
        if out is None:
            self.errors.append(f"{self.key(key)}: must be a number, got {_kind(value)}")
        elif low is not None and (out <= low if strict else out < low):
            bound = ">" if strict else ">="
            self.errors.append(f"{self.key(key)}: must be {bound} {low:g}, got {out:g}")
            return None
        return out

    def vector(self, key: str, n: int, *, required: bool = True) -> tuple[float, ...] | None:
        value = self.raw(key, required)
        if value is None:
            return None
        items = value if isinstance(value, list) else None
        numbers = [_number(v) for v in items] if items is not None else []
        if items is None or len(items) != n or any(v is None for v in numbers):
            shape = "[x, y]" if n == 2 else "[x, y, theta]"
            self.errors.append(f"{self.key(key)}: must be {shape} (numbers), got {value!r}")
            return None
        return tuple(v for v in numbers if v is not None)

    def text(self, key: str, choices: tuple[str, ...], default: str | None = None) -> str | None:
        value = self.raw(key, default is None)
        if value is None:
            return default
        if value not in choices:
            self.errors.append(
                f"{self.key(key)}: must be one of {', '.join(choices)}, got {value!r}"
            )
            return None
        return str(value)

    def finish(self) -> None:
        for key in self.data:
            if key not in self.used:
                self.errors.append(
                    f"{self.key(str(key))}: unknown key (valid: {', '.join(sorted(self.used))})"
                )


def _kind(value: object) -> str:
    hint = ""
    if isinstance(value, str) and _float_or_none(value) is not None:
        hint = " (YAML reads this as text: write 1.0e-2, not 1e-2)"
    return f"{value!r} ({type(value).__name__}){hint}"


def _float_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    out = float(value)
    return out if math.isfinite(out) else None


# ------------------------------------------------------------------ sections --


def _reference(data: object, errors: list[str]) -> Reference | None:
    f = _Fields(data, "reference", errors)
    kind = f.text("type", ("line", "circle", "waypoints"))
    before = len(errors)
    ref: Reference | None = None
    if kind == "line":
        start, speed = f.vector("start", 3), f.number("speed", low=0.0, strict=False)
        if start is not None and speed is not None and len(errors) == before:
            ref = _built(lambda: LineReference(Pose(*start), speed), "reference", errors)
    elif kind == "circle":
        ref = _circle(f, errors)
    elif kind == "waypoints":
        ref = _waypoints(f, errors)
    f.finish()
    return ref if len(errors) == before else None


def _circle(f: _Fields, errors: list[str]) -> Reference | None:
    speed = f.number("speed", low=0.0, strict=False)
    if "start_pose" in f.data:
        pose = f.vector("start_pose", 3)
        yaw_rate = f.number("yaw_rate")
        if pose is None or speed is None or yaw_rate is None:
            return None
        return _built(
            lambda: CircleReference.from_start_pose(Pose(*pose), speed, yaw_rate),
            "reference", errors,
        )
    center = f.vector("center", 2)
    radius = f.number("radius", low=0.0)
    angle = f.number("start_angle", required=False)
    direction = f.text("direction", ("ccw", "cw"), default="ccw")
    if center is None or radius is None or speed is None or direction is None:
        return None
    cx, cy = center
    return _built(
        lambda: CircleReference(
            (cx, cy), radius, speed, 0.0 if angle is None else angle,
            "ccw" if direction == "ccw" else "cw",
        ),
        "reference", errors,
    )


def _waypoints(f: _Fields, errors: list[str]) -> Reference | None:
    points = f.raw("points", True)
    speed = f.number("speed", low=0.0)
    limits: dict[str, float] = {}
    for key, field in _WAYPOINT_LIMITS.items():
        value = f.number(key, required=False, low=0.0, strict=key != "start_tau")
        if value is not None:
            limits[field] = value
    if points is None or speed is None:
        return None
    if not isinstance(points, list):
        errors.append(f"reference.points: must be a list of [x, y], got {_kind(points)}")
        return None
    for i, point in enumerate(points):
        ok = isinstance(point, list) and len(point) == 2
        if not ok or any(_number(v) is None for v in point):
            errors.append(f"reference.points[{i}]: must be [x, y] (numbers), got {point!r}")
            return None
    try:
        path_limits = PathLimits(cruise_speed_mps=speed, **limits)
    except ValueError as exc:
        errors.append(f"reference: {exc}")
        return None
    return _built(lambda: WaypointPath.build(points, path_limits), "reference.points", errors)


def _controller(data: object, errors: list[str]) -> tuple[str, tuple[tuple[str, float], ...]]:
    f = _Fields(data, "controller", errors)
    kind = f.text("type", tuple(CONTROLLER_KEYS))
    if kind is None:
        f.used.update(k for k in f.data)  # cannot tell which gains are valid
        return "", ()
    gains: dict[str, float] = {}
    for key, gain in CONTROLLER_KEYS[kind].items():
        value = f.number(key, required=False)
        if value is not None:
            gains[gain] = value
    f.finish()
    try:
        make_tracker(kind, **gains)
    except ValueError as exc:
        errors.append(f"controller: {_yaml_gain_names(str(exc), kind)}")
    return kind, tuple(sorted(gains.items()))


def _yaml_gain_names(message: str, kind: str) -> str:
    """Say 'A' where the tracker says 'a': name the key as the file spells it."""
    back = {gain: key for key, gain in CONTROLLER_KEYS[kind].items()}

    def name(match: re.Match[str]) -> str:
        return f"{match[1]}{back.get(match[2], match[2])}"

    # "gain b must", "gains b and d", "got b=4.0 d=3.0": only where a gain name stands.
    return re.sub(r"(\bgains? |\band |\s)(\w+)(?==| and | must)", name, message)


def _rover(data: object, errors: list[str]) -> RoverParams:
    if data is None:
        return RoverParams()
    f = _Fields(data, "rover", errors)
    ideal = f.raw("ideal", False)
    if ideal is not None and not isinstance(ideal, bool):
        errors.append(f"rover.ideal: must be true or false, got {_kind(ideal)}")
    lag_k = f.number("lag_k", required=False, low=0.0)
    if ideal is True and lag_k is not None:
        errors.append("rover.lag_k: contradicts rover.ideal: true (drop one)")
    if ideal is False and "lag_k" not in f.data:
        errors.append("rover.lag_k: missing (required when rover.ideal is false)")
    limits = {}
    for key, field in _ROVER_LIMITS.items():
        value = f.number(key, required=False, low=0.0)
        if value is not None:
            limits[field] = value
    f.finish()
    return RoverParams(lag_k=lag_k, limits=RoverLimits(**limits))


def _governor(data: object, errors: list[str]) -> GovernorSpec | None:
    f = _Fields(data, "governor", errors)
    max_lead = f.number("max_lead", low=0.0)
    slow_lead = f.number("slow_lead", required=False, low=0.0, strict=False)
    f.finish()
    if max_lead is None:
        return None
    if slow_lead is not None and slow_lead >= max_lead:
        errors.append(f"governor.slow_lead: must be < max_lead ({max_lead:g}), got {slow_lead:g}")
        return None
    return GovernorSpec(max_lead, slow_lead)


def _built(make: Callable[[], _T], where: str, errors: list[str]) -> _T | None:
    try:
        return make()
    except ValueError as exc:
        errors.append(f"{where}: {exc}")
        return None


def parse_scenario(data: object) -> Scenario:
    """Check one scenario mapping and build it.

    Raises:
        ScenarioError: listing every problem, one per line, by dotted key.
    """
    errors: list[str] = []
    f = _Fields(data, "", errors)
    name = f.raw("name", True)
    if name is not None and (not isinstance(name, str) or not name.strip()):
        errors.append(f"name: must be non-empty text, got {_kind(name)}")
    dt = f.number("dt", low=0.0)
    duration = f.number("duration", low=0.0)
    start = f.vector("start", 3)
    band = f.number("settle_band", required=False, low=0.0)
    reference = _reference(f.raw("reference", True), errors) if "reference" in f.data else None
    controller, gains = (
        _controller(f.raw("controller", True), errors) if "controller" in f.data else ("", ())
    )
    rover = _rover(f.raw("rover", False), errors)
    governor = _governor(f.raw("governor", False), errors) if "governor" in f.data else None
    if governor is not None and reference is not None and not isinstance(reference, WaypointPath):
        errors.append("governor: only applies to a waypoints reference")
    f.raw("reference", True)
    f.raw("controller", True)
    f.finish()
    if dt is not None and duration is not None and duration / dt > 2_000_000:
        errors.append(f"duration: {duration:g} s at dt {dt:g} s is over 2 000 000 steps")
    if errors or reference is None or dt is None or duration is None or start is None:
        raise ScenarioError("\n".join(errors))
    return Scenario(
        name=str(name), dt_s=dt, duration_s=duration, start=Pose(*start),
        reference=reference, controller=controller, gains=gains, rover=rover,
        governor=governor, settle_band_m=0.05 if band is None else band,
    )


def load_scenarios(path: Path) -> list[Scenario]:
    """Read a scenario file (one scenario or a list of them).

    Raises:
        ScenarioError: unreadable file, bad YAML (with its line), or bad scenarios,
            each problem prefixed by the file and the scenario it is in.
    """
    try:
        text = read_text_bounded(path, SIM_FILE_BYTES, "scenario file")
        data = load_yaml(text, str(path))
    except InputError as exc:
        raise ScenarioError(str(exc)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"{path}:{where}: invalid YAML: {problem}") from exc
    items = data if isinstance(data, list) else [data]
    if not items:
        raise ScenarioError(f"{path}: no scenarios (an empty list)")
    scenarios, problems = [], []
    for i, item in enumerate(items):
        label = item.get("name") if isinstance(item, Mapping) else None
        prefix = f"{path}: scenario {i}" + (f" ({label!r})" if label else "")
        try:
            scenarios.append(parse_scenario(item))
        except ScenarioError as exc:
            problems += [f"{prefix}: {line}" for line in str(exc).splitlines()]
    names = [s.name for s in scenarios]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        problems.append(f"{path}: name: duplicate scenario name(s) {', '.join(dupes)}")
    if problems:
        raise ScenarioError("\n".join(problems))
    return scenarios
