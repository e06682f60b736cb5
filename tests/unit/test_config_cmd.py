"""``neurotrack config``: the packaged template and unit, and the check of a file."""

from __future__ import annotations

from pathlib import Path

import pytest
from neurotrack.service.config import load_config

from neurotrack.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_defaults_prints_the_deploy_template_byte_for_byte(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "--defaults"]) == 0
    assert capsys.readouterr().out == (ROOT / "deploy" / "neurotrack.yaml").read_text()


def test_the_printed_template_passes_the_check(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    main(["config", "--defaults"])
    path = tmp_path / "neurotrack.yaml"
    path.write_text(capsys.readouterr().out)
    assert main(["config", "check", str(path)]) == 0
    assert load_config(path).link.url == load_config(None).link.url


def test_systemd_unit_prints_the_deploy_unit(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "--systemd-unit"]) == 0
    out = capsys.readouterr().out
    assert out == (ROOT / "deploy" / "neurotrack.service").read_text()
    assert "ExecStart=/opt/neurotrack/venv/bin/neurotrack run" in out


def test_check_accepts_a_good_file_and_says_what_it_will_do(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rover.yaml"
    path.write_text("link:\n  url: /dev/serial0,921600\n  auto_engage: false\n")
    assert main(["config", "check", str(path)]) == 0
    assert capsys.readouterr().out == (
        f"{path}: ok (link /dev/serial0,921600, ground station udpin:127.0.0.1:14560, "
        "controller neural at 50 Hz, auto_engage off)\n")


def test_check_lists_every_problem_with_its_dotted_key_and_exits_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("link:\n  url: 127.0.0.1:14550\n  stream_rate: 5\n"
                    "limits:\n  max_speed_mps: -1\n")
    assert main(["config", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"3 configuration problems in {path}:")
    for key in ("link.url: has no scheme", "link.stream_rate: unknown key",
                "limits.max_speed_mps: must be > 0"):
        assert f"  {key}" in err


def test_check_loads_a_can_links_dbc_as_the_daemon_would(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    packaged = tmp_path / "can.yaml"  # dbc_path null: the DBC inside the package
    packaged.write_text("link:\n  url: can:virtual:ch0\ncan:\n  dbc_path: null\n")
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("link:\n  url: can:virtual:ch0\ncan:\n  pose_xy_frame: POSE_XYZ\n")
    assert main(["config", "check", str(packaged)]) == 0
    assert main(["config", "check", str(wrong)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{wrong}: 1 configuration problem:")
    assert "can.pose_xy_frame: frame 'POSE_XYZ' is not in the DBC" in err


def test_config_without_an_action_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config"]) == 2
    assert "say --defaults, --systemd-unit or check FILE" in capsys.readouterr().err
