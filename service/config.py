"""The daemon's configuration: one YAML file, validated at start-up into typed sections.

``load_config(path, overrides)`` reads the file with ``yaml.safe_load`` only,
applies command-line overrides (dotted keys), and checks every setting against
the ranges declared once below, next to its default and unit. All problems are
collected and raised together as one :class:`ConfigError`, each with its dotted
key (``controller.k2: must be > 0, got -1``); unknown keys are errors too, with
a did-you-mean. Nothing here touches a link: ``neurotrack run`` exits with
status 2 on a bad config before opening anything.

Without a file the built-in defaults match the simulator's defaults, so
``neurotrack sim`` and ``neurotrack run`` in two terminals just work.
deploy/neurotrack.yaml documents every key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import yaml

from neurotrack.link.canlayout import CanSignalNames
from neurotrack.link.inputs import CONFIG_FILE_BYTES, InputError, clip, load_yaml, read_text_bounded
from neurotrack.link.signing import SigningKeyError, read_signing_key
from neurotrack.link.urls import LinkUrl, LinkUrlError, parse_link_url

from .errors import ConfigError, ConfigProblem


def _opt(default: Any, *, gt: float | None = None, ge: float | None = None,
         le: float | None = None, unit: str = "") -> Any:
    """A config field with its default, unit and range (checked at load)."""
    return field(default=default, metadata={"gt": gt, "ge": ge, "le": le, "unit": unit})


def default_state_dir(environ: Mapping[str, str] | None = None) -> Path:
    """Where missions and run logs go without ``storage.state_dir`` or --state-dir.

    Under systemd, the directory the unit's ``StateDirectory=neurotrack`` created
    (``$STATE_DIRECTORY``: /var/lib/neurotrack, writable by the service user even
    under ``ProtectSystem=strict``; the first one if several are listed); otherwise
    ``$XDG_STATE_HOME/neurotrack`` (``~/.local/state/neurotrack``) for a user's shell.
    """
    env = os.environ if environ is None else environ
    systemd = env.get("STATE_DIRECTORY", "").split(":")[0]
    if systemd:
        return Path(systemd)
    base = env.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "neurotrack"


@dataclass(frozen=True)
class LinkConfig:
    """The links: the autopilot (or CAN bus) and an optional ground-station endpoint."""

    url: str = "udpin:127.0.0.1:14550"  # autopilot link (MAVLink URL or can:IFACE:CHANNEL)
    gcs_url: str | None = "udpin:127.0.0.1:14560"  # second MAVLink endpoint; null: none
    system_id: int = _opt(1, ge=1, le=255)  # our MAVLink system id
    component_id: int = _opt(191, ge=1, le=255)  # our component id (ONBOARD_COMPUTER)
    autopilot_system: int = _opt(1, ge=1, le=255)  # sysid of the autopilot we trust
    autopilot_component: int = _opt(1, ge=1, le=255)  # its compid
    stream_rate_hz: float = _opt(50.0, gt=0.0, le=50.0, unit="Hz")  # requested pose rate
    telemetry_rate_hz: float = _opt(2.0, gt=0.0, le=50.0, unit="Hz")
    signing_key_path: Path | None = None  # MAVLink 2 signing key file (64 hex chars)
    auto_engage: bool = False  # set GUIDED + arm ourselves (off: the pilot engages)


@dataclass(frozen=True)
class CanConfig(CanSignalNames):
    """The CAN link: the DBC, the bitrate, and the frame and signal names (CanSignalNames)."""

    dbc_path: Path | None = None  # None: the packaged default DBC
    bitrate: int | None = None  # bus bitrate [bit/s] where the interface needs one


@dataclass(frozen=True)
class LoopConfig:
    """The fixed-rate control loop."""

    rate_hz: float = _opt(50.0, ge=10.0, le=200.0, unit="Hz")
    speedup: float = _opt(1.0, ge=1.0, le=1000.0)  # accelerated SITL only (loopback links)


DAEMON_TRACKER_TAU_S = 0.0  # the tracker's start-up ramp in the daemon: none (path.start_tau_s)


@dataclass(frozen=True)
class ControllerConfig:
    """Which tracker, and its gains (every other key of the section is a gain)."""

    type: str = "neural"  # neural | neural_bounded | backstepping | pure_pursuit
    gains: tuple[tuple[str, float], ...] = ()

    def gains_dict(self) -> dict[str, float]:
        """The gains as keyword arguments for make_tracker.

        ``tau_s`` defaults to 0 here, not to the tracker's own 0.5 s: the daemon's
        reference is a path from rest whose ``path.start_tau_s`` ramp already starts it
        smoothly, and a second ramp on top (the tracker's, on vd and wd) only delays the
        first motion (issue 13 item 2: one start-up ramp, not two stacked).
        """
        return {"tau_s": DAEMON_TRACKER_TAU_S, **dict(self.gains)}


@dataclass(frozen=True)
class LimitsConfig:
    """The rover's limits; every command leaving the daemon is clamped to them."""

    max_speed_mps: float = _opt(1.0, gt=0.0, le=20.0, unit="m/s")
    max_accel_mps2: float = _opt(1.0, gt=0.0, le=20.0, unit="m/s^2")
    max_yaw_rate_rad_s: float = _opt(1.5, gt=0.0, le=10.0, unit="rad/s")
    max_yaw_accel_rad_s2: float = _opt(3.0, gt=0.0, le=100.0, unit="rad/s^2")
    # how long the vehicle's speed trails a change of command: a stop's command leads
    # the reference's deceleration by it (control/tick.py); 0: no lead
    speed_lag_s: float = _opt(0.4, ge=0.0, le=2.0, unit="s")
    # auto: ask the autopilot (its servo functions); car: cannot turn in place; skid: can
    steering: str = "auto"


@dataclass(frozen=True)
class PathConfig:
    """How waypoints become a reference (speed profile, corners, governor)."""

    cruise_speed_mps: float = _opt(0.8, gt=0.0, le=20.0, unit="m/s")
    max_accel_mps2: float = _opt(0.5, gt=0.0, le=20.0, unit="m/s^2")
    max_lateral_accel_mps2: float = _opt(0.5, gt=0.0, le=20.0, unit="m/s^2")
    max_yaw_rate_rad_s: float = _opt(0.8, gt=0.0, le=10.0, unit="rad/s")
    turn_radius_m: float | None = _opt(1.3, gt=0.0, le=100.0, unit="m")  # None: tightest
    # > 0: corners pass through their waypoints by swerving out at this yaw rate; 0: round
    swerve_yaw_rate_rad_s: float = _opt(0.04, ge=0.0, le=1.0, unit="rad/s")
    # A skid vehicle's corner radius (limits.steering, or as detected); None: turn_radius_m
    skid_turn_radius_m: float | None = _opt(0.5, gt=0.0, le=100.0, unit="m")
    # A car's corners pass through their waypoints on paths up to this speed; faster, they
    # are rounded inside (a skid's always pass through); None: at any speed
    pass_through_max_speed_mps: float | None = _opt(1.8, gt=0.0, le=20.0, unit="m/s")
    start_tau_s: float = _opt(0.5, ge=0.0, le=10.0, unit="s")  # the paper's start-up ramp
    arrival_tolerance_m: float = _opt(0.3, gt=0.0, le=10.0, unit="m")
    reverse_start: bool = True  # a car with its first waypoint behind it backs up first
    max_lead_m: float = _opt(1.0, gt=0.0, le=100.0, unit="m")  # governor: reference waits


@dataclass(frozen=True)
class SafetyConfig:
    """When the daemon refuses to move the rover (see safety.py for the diagram)."""

    pose_timeout_s: float = _opt(0.3, gt=0.0, le=10.0, unit="s")
    max_pose_jump_m: float = _opt(1.0, gt=0.0, le=100.0, unit="m")
    reanchor_after_s: float = _opt(3.0, gt=0.0, le=60.0, unit="s")
    abort_distance_m: float = _opt(3.0, gt=0.0, le=1000.0, unit="m")
    vehicle_timeout_s: float = _opt(3.0, gt=0.0, le=30.0, unit="s")


ON_START = ("hold", "resume", "restart")
STEERING = ("auto", "car", "skid")
MISSION_SOURCES = ("daemon", "autopilot")


@dataclass(frozen=True)
class MissionConfig:
    """What a (re)started daemon does with the mission it finds (the restart rules)."""

    on_start: str = "hold"  # hold | resume | restart (service/control/engagement.py)
    source: str = "daemon"  # daemon (uploaded to 1/191) | autopilot (its own mission, 1/1)


@dataclass(frozen=True)
class StorageConfig:
    """Where the mission store and run logs live."""

    state_dir: Path = field(default_factory=default_state_dir)
    run_log: bool = True  # write <state_dir>/runs/run-<UTC>.csv (service/runlog.py)
    run_log_max_mb: float = _opt(16.0, gt=0.0, le=1024.0, unit="MB")  # rotate a file at this
    run_logs_keep_mb: float = _opt(180.0, gt=0.0, le=100_000.0, unit="MB")  # all of runs/
    log_level: str = "info"  # debug | info | warning | error

    @property
    def mission_path(self) -> Path:
        """The mission store file."""
        return self.state_dir / "mission.json"

    @property
    def runs_dir(self) -> Path:
        """The run-log folder."""
        return self.state_dir / "runs"


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    link: LinkConfig = field(default_factory=LinkConfig)
    can: CanConfig = field(default_factory=CanConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    path: PathConfig = field(default_factory=PathConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    storage: StorageConfig = field(default_factory=StorageConfig)
    signing_key: bytes | None = None  # read from link.signing_key_path at load

    @property
    def link_url(self) -> LinkUrl:
        """The parsed autopilot link URL (validated at load)."""
        return parse_link_url(self.link.url)

    @property
    def gcs_link_url(self) -> LinkUrl | None:
        """The parsed GCS link URL, if one is configured."""
        if self.link.gcs_url is None:
            return None
        return parse_link_url(self.link.gcs_url, kinds=("mavlink",))


SECTIONS: dict[str, type[Any]] = {
    "link": LinkConfig, "can": CanConfig, "loop": LoopConfig, "controller": ControllerConfig,
    "limits": LimitsConfig, "path": PathConfig, "safety": SafetyConfig,
    "mission": MissionConfig, "storage": StorageConfig,
}
LOG_LEVELS = ("debug", "info", "warning", "error")


def _did_you_mean(name: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(name, valid, n=1)
    return f"; did you mean {close[0]!r}?" if close else f"; valid: {', '.join(valid)}"


def _type_name(value: object) -> str:
    return "null" if value is None else type(value).__name__


def _convert(value: object, hint: Any) -> object:
    """Convert a YAML value to a field type; ValueError says what was expected."""
    args = get_args(hint)
    if get_origin(hint) in (Union, types.UnionType) and type(None) in args:
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ValueError(f"must be true or false, got {clip(value)} ({_type_name(value)})")
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ValueError(f"must be an integer, got {clip(value)} ({_type_name(value)})")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                number = float(value)
            except OverflowError:  # a 400-digit integer
                number = math.inf
            if not math.isfinite(number):
                raise ValueError(f"must be a finite number, got {clip(value)}")
            return number
        raise ValueError(f"must be a number, got {clip(value)} ({_type_name(value)})")
    if hint is str:
        if isinstance(value, str):
            return value
        raise ValueError(f"must be a string, got {clip(value)} ({_type_name(value)})")
    if hint is Path:
        if isinstance(value, str) and value:
            return Path(value).expanduser()
        raise ValueError(f"must be a path string, got {clip(value)} ({_type_name(value)})")
    raise TypeError(f"unsupported config type {hint}")  # a bug in this module


def _check_range(value: object, meta: Mapping[str, Any]) -> str | None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return None
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    for bound, ok, text in (("gt", value > (meta.get("gt") or 0), ">"),
                            ("ge", value >= (meta.get("ge") or 0), ">="),
                            ("le", value <= (meta.get("le") or 0), "<=")):
        if meta.get(bound) is not None and not ok:
            return f"must be {text} {meta[bound]:g}{unit}, got {_shown(value)}"
    return None


def _shown(value: int | float) -> str:
    """A number for a message: ``:g``, or clipped if it is an integer past float range."""
    try:
        return f"{value:g}"
    except OverflowError:
        return clip(value)


def _build_section(name: str, raw: object, problems: list[ConfigProblem]) -> Any:
    cls = SECTIONS[name]
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        problems.append(ConfigProblem(name, f"must be a mapping, got {_type_name(raw)}"))
        return cls()
    if cls is ControllerConfig:
        return _build_controller(raw, problems)
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, object] = {}
    for key, value in raw.items():
        dotted = f"{name}.{key}"
        if key not in fields:
            problems.append(ConfigProblem(dotted, "unknown key" + _did_you_mean(
                str(key), list(fields))))
            continue
        try:
            converted = _convert(value, hints[key])
        except ValueError as exc:
            problems.append(ConfigProblem(dotted, str(exc)))
            continue
        error = _check_range(converted, fields[key].metadata)
        if error:
            problems.append(ConfigProblem(dotted, error))
            continue
        values[key] = converted
    return cls(**values)


def _build_controller(raw: dict[Any, Any], problems: list[ConfigProblem]) -> ControllerConfig:
    kind = raw.get("type", ControllerConfig.type)
    if not isinstance(kind, str):
        problems.append(ConfigProblem("controller.type", f"must be a string, got {kind!r}"))
        kind = ControllerConfig.type
    gains: list[tuple[str, float]] = []
    for key, value in raw.items():
        if key == "type":
            continue
        try:
            gains.append((str(key), float(_convert(value, float))))  # type: ignore[arg-type]
        except ValueError as exc:
            problems.append(ConfigProblem(f"controller.{key}", str(exc)))
    return ControllerConfig(type=kind, gains=tuple(gains))


def _check_tracker(controller: ControllerConfig, problems: list[ConfigProblem]) -> None:
    """Check the tracker kind and gains against the tracker factory; keys per gain."""
    from neurotrack.controllers import TRACKER_KINDS, GainError, make_tracker, tracker_gains

    if controller.type not in TRACKER_KINDS:
        problems.append(ConfigProblem("controller.type", f"unknown tracker {controller.type!r}"
                                      + _did_you_mean(controller.type, list(TRACKER_KINDS))))
        return
    valid = list(tracker_gains(controller.type))
    known = []
    for name, value in controller.gains:
        if name not in valid:
            problems.append(ConfigProblem(f"controller.{name}", (
                f"unknown gain for tracker {controller.type!r}" + _did_you_mean(name, valid))))
            continue
        known.append((name, value))
        try:
            make_tracker(controller.type, **{name: value})
        except GainError as exc:  # this gain alone is out of range
            problems.append(ConfigProblem(f"controller.{exc.gain}", exc.problem))
            known.pop()
        except ValueError:
            pass  # alone it conflicts with the other defaults (b != d): judged below
    try:
        make_tracker(controller.type, **dict(known))
    except ValueError as exc:  # combinations (e.g. b != d)
        if not any(p.key.startswith("controller.") for p in problems):
            problems.append(ConfigProblem("controller", str(exc)))


def _check_cruise_reachable(config: Config, problems: list[ConfigProblem]) -> None:
    """A cruise the reference governor's braking curve would cap is refused, naming it."""
    from neurotrack.governor import TRACKING_LAG_M, lead_needed_m, reachable_speed_mps

    path = config.path
    top = reachable_speed_mps(path.max_accel_mps2, path.max_lead_m)
    if path.cruise_speed_mps <= top * (1.0 + 1e-9):
        return
    lead = lead_needed_m(path.cruise_speed_mps, path.max_accel_mps2)
    accel = path.cruise_speed_mps**2 / (2.0 * 0.8 * max(path.max_lead_m - TRACKING_LAG_M, 1e-9))
    problems.append(ConfigProblem("path.cruise_speed_mps", (
        f"{path.cruise_speed_mps:g} m/s would never be reached: the reference waits for "
        f"the rover by braking to stop within path.max_lead_m ({path.max_lead_m:g} m) at "
        f"0.8 x path.max_accel_mps2 ({path.max_accel_mps2:g} m/s^2), which caps it at "
        f"{top:.2f} m/s with the rover {TRACKING_LAG_M:g} m behind; raise path.max_lead_m "
        f"to at least {math.ceil(lead * 10.0) / 10.0:g} m, or path.max_accel_mps2 to "
        f"at least {math.ceil(accel * 100.0) / 100.0:g}, or lower the cruise")))


def _only_loopback_interfaces() -> bool:
    """True inside a network namespace whose only interface is lo (udp_multicast SITL)."""
    try:
        return set(os.listdir("/sys/class/net")) <= {"lo"}
    except OSError:
        return False


def _is_pseudo_terminal(url: LinkUrl) -> bool:
    """True for a serial link whose device is (or links to) a pseudo-terminal.

    Anything under /dev/pts/ is a pty: a virtual cable on this machine (SITL over a
    pty pair), never a real autopilot. A symlink counts by its target, also while that
    target is absent (a cable unplugged at start).
    """
    return url.scheme == "serial" and os.path.realpath(url.device).startswith("/dev/pts/")


def _check_links(config: Config, problems: list[ConfigProblem]) -> list[LinkUrl]:
    urls: list[LinkUrl] = []
    for key, url in (("link.url", config.link.url), ("link.gcs_url", config.link.gcs_url)):
        if url is None:
            continue
        kinds = ("mavlink",) if key == "link.gcs_url" else ("mavlink", "can", "memory")
        try:
            urls.append(parse_link_url(url, kinds))
        except LinkUrlError as exc:
            problems.append(ConfigProblem(key, f"{exc.problem} (got {url!r})"))
    if len(urls) == 2 and urls[0].kind == "mavlink" and urls[0].pymavlink == urls[1].pymavlink:
        problems.append(ConfigProblem("link.gcs_url", (
            f"must differ from link.url ({config.link.url!r}): two links cannot share "
            "one endpoint")))
    return urls


def _check_cross(config: Config, urls: list[LinkUrl], problems: list[ConfigProblem]) -> None:
    if config.path.cruise_speed_mps > config.limits.max_speed_mps:
        problems.append(ConfigProblem("path.cruise_speed_mps", (
            f"must be <= limits.max_speed_mps ({config.limits.max_speed_mps:g}), "
            f"got {config.path.cruise_speed_mps:g}")))
    _check_cruise_reachable(config, problems)
    if config.path.max_yaw_rate_rad_s > config.limits.max_yaw_rate_rad_s:
        problems.append(ConfigProblem("path.max_yaw_rate_rad_s", (
            f"must be <= limits.max_yaw_rate_rad_s ({config.limits.max_yaw_rate_rad_s:g}), "
            f"got {config.path.max_yaw_rate_rad_s:g}")))
    if config.safety.pose_timeout_s < 2.0 / config.loop.rate_hz:
        problems.append(ConfigProblem("safety.pose_timeout_s", (
            f"must cover at least two control periods ({2.0 / config.loop.rate_hz:g} s), "
            f"got {config.safety.pose_timeout_s:g}")))
    if config.storage.run_logs_keep_mb < 2 * config.storage.run_log_max_mb:
        problems.append(ConfigProblem("storage.run_logs_keep_mb", (
            f"must be at least twice storage.run_log_max_mb "
            f"({2 * config.storage.run_log_max_mb:g} MB), got "
            f"{config.storage.run_logs_keep_mb:g}")))
    if config.limits.steering not in STEERING:
        problems.append(ConfigProblem("limits.steering", (
            f"must be one of {', '.join(STEERING)}, got {config.limits.steering!r}")))
    if config.mission.on_start not in ON_START:
        problems.append(ConfigProblem("mission.on_start", (
            f"must be one of {', '.join(ON_START)}, got {config.mission.on_start!r}")))
    if config.mission.source not in MISSION_SOURCES:
        problems.append(ConfigProblem("mission.source", (
            f"must be one of {', '.join(MISSION_SOURCES)}, got {config.mission.source!r}")))
    elif config.mission.source == "autopilot" and urls and urls[0].kind != "mavlink":
        problems.append(ConfigProblem("mission.source", (
            f"autopilot needs a MAVLink autopilot link, but link.url is {config.link.url!r}: "
            "use mission.source: daemon (missions uploaded to the daemon)")))
    if config.storage.log_level not in LOG_LEVELS:
        problems.append(ConfigProblem("storage.log_level", (
            f"must be one of {', '.join(LOG_LEVELS)}, got {config.storage.log_level!r}")))
    if config.loop.speedup != 1.0:
        for url in urls:
            netns_ok = url.interface == "udp_multicast" and _only_loopback_interfaces()
            if not (url.is_loopback or netns_ok or _is_pseudo_terminal(url)):
                problems.append(ConfigProblem("loop.speedup", (
                    "accelerated time is for SITL only: every link must be loopback or "
                    f"virtual, but {str(url)!r} is not")))


def _read_signing_key(path: Path | None, problems: list[ConfigProblem]) -> bytes | None:
    if path is None:
        return None
    try:
        return read_signing_key(path)
    except SigningKeyError as exc:
        problems.append(ConfigProblem("link.signing_key_path", str(exc)))
        return None


def _set_dotted(data: dict[str, Any], dotted: str, value: object) -> None:
    section, _, key = dotted.partition(".")
    target = data.setdefault(section, {})
    if isinstance(target, dict):
        target[key] = value


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = read_text_bounded(path, CONFIG_FILE_BYTES, "config file")
        data = load_yaml(text, str(path))
    except InputError as exc:
        message = str(exc).removeprefix(f"{path}: ")
        if not path.exists():
            message = f"config file not found: {path}"
        raise ConfigError.single("", message, str(path)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        reason = getattr(exc, "problem", None) or str(exc)
        raise ConfigError.single("", f"YAML syntax error{where}: {clip(reason)}",
                                 str(path)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError.single("", f"top level must be a mapping, got {_type_name(data)}",
                                 str(path))
    return data


def load_config(path: Path | str | None = None,
                overrides: Mapping[str, object] | None = None) -> Config:
    """Read, merge and validate the configuration.

    Args:
        path: the YAML file, or None for the built-in defaults.
        overrides: dotted keys -> values from the command line (``{"loop.rate_hz": 100}``);
            they win over the file and are validated like it.

    Returns:
        The typed, validated configuration.

    Raises:
        ConfigError: every problem found, each with its dotted key.
    """
    source = None if path is None else str(path)
    data = {} if path is None else _read_yaml(Path(path))
    for dotted, value in (overrides or {}).items():
        _set_dotted(data, dotted, value)
    config = _validate(data, source)
    problems: list[ConfigProblem] = []
    key = _read_signing_key(config.link.signing_key_path, problems)
    if problems:
        raise ConfigError(problems, source)
    return dataclasses.replace(config, signing_key=key)


def config_with(config: Config, changes: Mapping[str, object],
                source: str | None = None) -> Config:
    """``config`` with some settings changed, validated exactly as a loaded file is.

    Every section is turned back into the values a YAML file would hold, the changes
    (dotted keys) are set over them, and the result goes through the same checks as
    :func:`load_config` (types, ranges, the tracker's gains, the cross checks). The
    signing key already read is kept.

    Raises:
        ConfigError: every problem, with its dotted key (``source`` names where the
            changes came from).
    """
    data = config_as_data(config)
    for dotted, value in changes.items():
        _set_dotted(data, dotted, value)
    return dataclasses.replace(_validate(data, source), signing_key=config.signing_key)


def config_as_data(config: Config) -> dict[str, dict[str, Any]]:
    """The configuration as the plain values a YAML file would hold (paths as strings)."""
    data: dict[str, dict[str, Any]] = {}
    for name in SECTIONS:
        section = getattr(config, name)
        if isinstance(section, ControllerConfig):
            data[name] = {"type": section.type, **dict(section.gains)}
            continue
        values = {}
        for f in dataclasses.fields(section):
            value = getattr(section, f.name)
            values[f.name] = str(value) if isinstance(value, Path) else value
        data[name] = values
    return data


def _validate(data: dict[str, Any], source: str | None) -> Config:
    """Build and check a configuration from plain data (everything but the key file)."""
    problems: list[ConfigProblem] = []
    sections: dict[str, Any] = {}
    for name, raw in data.items():
        if name not in SECTIONS:
            problems.append(ConfigProblem(str(name), "unknown section" + _did_you_mean(
                str(name), list(SECTIONS))))
            continue
        sections[name] = _build_section(name, raw, problems)
    config = Config(**sections)
    urls = _check_links(config, problems)
    _check_tracker(config.controller, problems)
    _check_cross(config, urls, problems)
    if problems:
        raise ConfigError(problems, source)
    return config
