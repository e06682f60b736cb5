"""The defaults the docs state are the defaults the code has.

Each check reads a table or sentence of a doc and the value from the code, so a change
to either side that the other does not follow fails here.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest
from neurotrack.service.config import LinkConfig, LoopConfig, SafetyConfig
from neurotrack.sim import demo
from neurotrack.sim.sim_cli import build_parser

from neurotrack.geometry import Pose

ROOT = Path(__file__).resolve().parents[2]
FLAG_ROW = re.compile(r"^\| `(--[\w-]+)[^|]*\| ([^|]+?) \|", re.MULTILINE)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _doc(name: str) -> str:
    return (ROOT / name).read_text()


def _default(parser: argparse.ArgumentParser, flag: str) -> object:
    for action in parser._actions:  # argparse has no public lookup by option string
        if flag in action.option_strings:
            return action.default
    raise AssertionError(f"{flag} is documented but the parser has no such flag")


def _sim_rows() -> list[tuple[str, str]]:
    return FLAG_ROW.findall(_doc("docs/SIMULATOR.md"))


def test_the_simulator_flag_table_is_found() -> None:
    assert len(_sim_rows()) >= 20


@pytest.mark.parametrize(("flag", "documented"), _sim_rows(), ids=[f for f, _ in _sim_rows()])
def test_each_simulator_flag_default_in_the_docs_is_the_parser_s(flag: str,
                                                                 documented: str) -> None:
    default = _default(build_parser(), flag)
    text = documented.strip("`")
    if text in {"off", "none", "until stopped"}:
        assert default is None
    elif flag == "--dbc":
        assert Path(str(default)).resolve() == (ROOT / text).resolve()
    elif flag == "--max-speed":  # one row for the four limits
        limits = [_default(build_parser(), f) for f in
                  ("--max-speed", "--max-accel", "--max-yaw-rate", "--max-yaw-accel")]
        assert limits == [float(n) for n in NUMBER.findall(text)]
    elif NUMBER.fullmatch(text):
        assert default == pytest.approx(float(text))
    elif flag in {"--start", "--home", "--noise"}:
        assert isinstance(default, tuple | Pose)
        values = (default.x, default.y, default.theta) if isinstance(default, Pose) else default
        assert values == pytest.approx(tuple(float(n) for n in NUMBER.findall(text)))
    else:
        assert default == text


def test_the_daemon_s_endpoint_defaults_are_the_documented_ones() -> None:
    text = _doc("docs/DAEMON.md")
    link = LinkConfig()
    assert f"| autopilot link (`link.url`, `--link`) | `{link.url}` |" in text
    assert f"| GCS link (`link.gcs_url`, `--gcs`) | `{link.gcs_url}` |" in text
    assert f"default `{link.gcs_url}`" in _doc("docs/CLI.md")


def test_the_control_rate_and_pose_timeout_defaults_are_the_documented_ones() -> None:
    loop_rate = LoopConfig().rate_hz
    assert f"`--rate HZ`: control rate, 10 to 200 Hz (default {loop_rate:g})" in _doc(
        "docs/CLI.md")
    assert f"`safety.pose_timeout_s` ({SafetyConfig().pose_timeout_s:g} s by default)" in _doc(
        "README.md")


def test_the_telemetry_rate_the_docs_give_is_the_default() -> None:
    rate = f"{LinkConfig().telemetry_rate_hz:g} Hz"
    assert f"NAMED_VALUE_FLOAT, {rate}" in _doc("docs/ARCHITECTURE.md")
    assert f"NAMED_VALUE_FLOAT at {rate}" in _doc("docs/DAEMON.md")


def test_the_demo_speedup_default_is_the_documented_one() -> None:
    assert f"1 to 50 (default {demo.DEFAULT_SPEEDUP:g})" in _doc("docs/CLI.md")
