"""Configuration: every kind of problem is reported with its dotted key, exit status 2.

That no link is touched first is checked against a real socket in
tests/contract/test_config_startup.py; the real process in tests/sitl/test_config_process.py."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from neurotrack.service.cli import run as run_cli
from neurotrack.service.config import SECTIONS, Config, default_state_dir, load_config
from neurotrack.service.errors import ConfigError, TransportUnavailable
from neurotrack.service.transports.registry import BACKENDS, load_backend

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "neurotrack.yaml"
    path.write_text(text)
    return path


def _run(path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str]:
    status = run_cli.main("run", ["--config", str(path), *extra])
    return status, capsys.readouterr().err


def test_a_missing_file_exits_2_naming_the_file(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    status, err = _run(tmp_path / "absent.yaml", capsys)
    assert status == 2
    assert "config file not found" in err
    assert "absent.yaml" in err


def test_a_yaml_syntax_error_exits_2_naming_the_line(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "loop:\n  rate_hz: 50\nlink: [udpin\n")
    status, err = _run(path, capsys)
    assert status == 2
    assert "YAML syntax error at line" in err


def test_unsafe_yaml_tags_are_refused_not_executed(tmp_path: Path) -> None:
    path = _write(tmp_path, "loop: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ConfigError, match="YAML syntax error"):
        load_config(path)


def test_several_problems_are_all_reported_at_once(tmp_path: Path) -> None:
    path = _write(tmp_path, (
        "link:\n  url: serial:/dev/ttyACM0:fast\n  auto_engage: yes please\n"
        "loop:\n  rate_hz: 5\ncontroller:\n  k2: -1\n  k3: 0\nsafety:\n  abort_distance: 1\n"))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert set(info.value.keys) == {"link.url", "link.auto_engage", "loop.rate_hz",
                                    "controller.k2", "controller.k3", "safety.abort_distance"}
    assert str(path) in str(info.value)


def test_speedup_is_refused_on_a_link_that_can_leave_the_machine() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, {"link.url": "udpin:0.0.0.0:14550", "loop.speedup": 10})
    assert info.value.keys == ("loop.speedup",)
    with pytest.raises(ConfigError):
        load_config(None, {"link.url": "/dev/ttyACM0,57600", "loop.speedup": 10})
    ok = load_config(None, {"link.url": "udpin:127.0.0.1:14550", "loop.speedup": 10})
    assert ok.loop.speedup == 10.0


def test_speedup_is_allowed_on_a_pseudo_terminal_cable() -> None:
    # A pty cannot leave the machine: SITL over a pty pair may run accelerated.
    ok = load_config(None, {"link.url": "/dev/pts/7,115200", "loop.speedup": 10})
    assert ok.loop.speedup == 10.0


def test_the_gcs_link_must_not_reuse_the_autopilot_endpoint() -> None:
    with pytest.raises(ConfigError, match=r"must differ from link\.url") as info:
        load_config(None, {"link.url": "udpin:127.0.0.1:14550",
                           "link.gcs_url": "udpin:127.0.0.1:14550"})
    assert info.value.keys == ("link.gcs_url",)


def test_signing_key_is_read_as_hex_and_a_short_key_is_an_error(tmp_path: Path) -> None:
    good = tmp_path / "good.key"
    good.write_text("ab" * 32 + "\n")
    config = load_config(None, {"link.signing_key_path": str(good)})
    assert config.signing_key == bytes.fromhex("ab" * 32)
    short = tmp_path / "short.key"
    short.write_text("abcd")
    with pytest.raises(ConfigError) as info:
        load_config(None, {"link.signing_key_path": str(short)})
    assert info.value.keys == ("link.signing_key_path",)


def test_built_in_defaults_match_the_simulator_topology() -> None:
    config = load_config()
    assert config.link.url == "udpin:127.0.0.1:14550"  # the sim sends to udpout:...:14550
    assert config.link.gcs_url == "udpin:127.0.0.1:14560"
    assert config.link.auto_engage is False
    assert config.safety.pose_timeout_s == 0.3
    assert config.controller.type == "neural"


def test_the_daemon_s_one_start_ramp_is_the_path_s_the_tracker_adds_none_unless_asked(
        tmp_path: Path) -> None:
    from neurotrack.service.control.compose import tracker_of

    for config in (load_config(None), load_config(ROOT / "deploy" / "neurotrack.yaml")):
        assert getattr(tracker_of(config), "params").tau_s == 0.0  # noqa: B009
        assert config.path.start_tau_s > 0.0
    asked = load_config(_write(tmp_path, "controller:\n  tau_s: 0.3\n"))
    assert getattr(tracker_of(asked), "params").tau_s == 0.3  # noqa: B009


def test_a_cruise_the_governor_would_cap_is_refused_naming_the_lead_that_would_reach_it(
        ) -> None:
    fast = {"path.cruise_speed_mps": 2.0, "limits.max_speed_mps": 2.0}
    with pytest.raises(ConfigError, match=(
            r"path\.cruise_speed_mps: 2 m/s would never be reached: .* path\.max_lead_m "
            r"\(1 m\) .* caps it at 0\.80 m/s .* raise path\.max_lead_m to at least 5\.2 m")):
        load_config(None, fast)
    assert load_config(None, {**fast, "path.max_lead_m": 5.2}).path.cruise_speed_mps == 2.0
    assert load_config(None).path.cruise_speed_mps == 0.8  # the stock cruise is reachable


def test_the_bounded_turn_tracker_and_its_turn_gains_load(tmp_path: Path) -> None:
    path = _write(tmp_path, "controller:\n  type: neural_bounded\n  k2: 3\n  a_w: 8\n"
                            "  b_w: 1.2\n")
    config = load_config(path)
    assert config.controller.type == "neural_bounded"
    assert config.controller.gains_dict() == {"tau_s": 0.0, "k2": 3.0, "a_w": 8.0, "b_w": 1.2}
    with pytest.raises(ConfigError, match=r"controller\.b_w: must be > 0, got 0"):
        load_config(_write(tmp_path, "controller:\n  type: neural_bounded\n  b_w: 0\n"))


def test_flags_override_the_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "loop:\n  rate_hz: 20\n")
    args = run_cli._parser("run").parse_args(
        ["--rate", "100", "--gcs", "none", "--link", "can:virtual:ch0", "--auto-engage",
         "--state-dir", str(tmp_path)])
    config = load_config(path, run_cli.overrides_from_args(args))
    assert config.loop.rate_hz == 100.0
    assert config.link.gcs_url is None
    assert config.link_url.kind == "can"
    assert config.link_url.channel == "ch0"
    assert config.link.auto_engage is True
    assert config.storage.state_dir == tmp_path


def test_the_shipped_config_is_valid_and_documents_every_key() -> None:
    path = ROOT / "deploy" / "neurotrack.yaml"
    config = load_config(path)
    assert isinstance(config, Config)
    text = path.read_text()
    # Each key once (yaml.safe_load keeps a repeated key's last value silently).
    for node in [n for n in yaml.compose(text).value if isinstance(n[1], yaml.MappingNode)]:
        keys = [k.value for k, _ in node[1].value]
        assert len(keys) == len(set(keys)), f"{node[0].value}: a key is repeated"
    for section, cls in SECTIONS.items():
        assert f"\n{section}:\n" in text
        for f in dataclasses.fields(cls):
            if f.name != "gains":  # a key left at its default is shown commented out
                shown = f"  {f.name}:" in text or f"  # {f.name}:" in text
                assert shown, f"{section}.{f.name} is not documented"


def test_under_systemd_the_state_dir_is_the_units_state_directory(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The shipped unit has StateDirectory=neurotrack; the shipped config leaves
    # state_dir unset, so the daemon uses what systemd created for it.
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/neurotrack")
    config = load_config(ROOT / "deploy" / "neurotrack.yaml")
    assert config.storage.state_dir == Path("/var/lib/neurotrack")


def test_outside_systemd_the_state_dir_is_under_xdg_state_home(tmp_path: Path) -> None:
    assert default_state_dir({"XDG_STATE_HOME": str(tmp_path)}) == tmp_path / "neurotrack"
    assert default_state_dir({}) == Path.home() / ".local" / "state" / "neurotrack"
    assert default_state_dir({"STATE_DIRECTORY": "/var/lib/a:/var/lib/b",
                              "XDG_STATE_HOME": str(tmp_path)}) == Path("/var/lib/a")


# ------------------------------------------------------------- link URLs and backends


def test_a_serial_link_without_a_baud_rate_opens_at_115200_as_documented() -> None:
    # The old registry gave `--link /dev/ttyUSB0` 57600 (docs/MAVLINK.md promised 115200).
    config = load_config(None, {"link.url": "/dev/ttyUSB0"})
    assert config.link_url.baud == 115200
    assert config.link_url.pymavlink == "/dev/ttyUSB0,115200"


def test_a_bad_link_url_is_reported_under_its_key_with_the_mistake_and_the_value() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, {"link.url": "/dev/ttyAMA0:921600"})
    assert info.value.keys == ("link.url",)
    assert ("link.url: the baud rate goes after a comma: /dev/ttyAMA0,921600 "
            "(or serial:/dev/ttyAMA0:921600) (got '/dev/ttyAMA0:921600')") in str(info.value)


def test_the_gcs_link_must_be_mavlink() -> None:
    with pytest.raises(ConfigError, match=r"link.gcs_url: must be a MAVLink URL .* got a can URL"):
        load_config(None, {"link.gcs_url": "can:virtual:ch0"})


def test_speedup_accepts_a_loopback_url_written_with_slashes() -> None:
    # udpin://127.0.0.1:... once parsed to host "//127.0.0.1", which was not loopback.
    config = load_config(None, {"link.url": "udpin://127.0.0.1:14550", "loop.speedup": 10})
    assert config.link_url.host == "127.0.0.1"


def test_an_unknown_backend_name_lists_the_valid_ones() -> None:
    with pytest.raises(ConfigError, match="'usb2can'; valid: can, mavlink, memory"):
        load_backend("usb2can")


def test_a_backend_that_cannot_be_imported_is_transport_unavailable(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(BACKENDS, "memory", ("neurotrack.service.transports.absent", "X"))
    with pytest.raises(TransportUnavailable) as info:
        load_backend("memory")
    assert isinstance(info.value.__cause__, ImportError)


def test_a_gain_error_carries_the_gain_and_the_problem_as_data() -> None:
    # The config keys its report by these fields; it parses no exception text.
    from neurotrack.controllers import GainError, make_tracker

    with pytest.raises(GainError) as info:
        make_tracker("neural", k2=-1.0)
    assert (info.value.gain, info.value.problem) == ("k2", "must be > 0, got -1.0")
    assert str(info.value) == "tracker 'neural': gain k2 must be > 0, got -1.0"
    with pytest.raises(ConfigError) as config_error:
        load_config(None, {"controller.k2": -1.0})
    assert [(p.key, p.message) for p in config_error.value.problems] == [
        ("controller.k2", "must be > 0, got -1.0")]


def test_following_the_autopilots_mission_needs_a_mavlink_link() -> None:
    assert load_config(None, {"mission.source": "autopilot"}).mission.source == "autopilot"
    with pytest.raises(ConfigError) as info:
        load_config(None, {"mission.source": "autopilot", "link.url": "can:virtual:x"})
    assert info.value.keys == ("mission.source",)
    assert "use mission.source: daemon" in str(info.value)
    with pytest.raises(ConfigError, match=r"mission\.source: must be one of daemon, autopilot"):
        load_config(None, {"mission.source": "gcs"})
