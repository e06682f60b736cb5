"""The scoreboard's daemon configs (benchmarks/bench_ardupilot.py --kinds): the stock
file with only the links' neighbours changed, each one loadable as the daemon would."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml
from neurotrack.service.config import load_config

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.bench_ardupilot import _edits, kind_edits  # noqa: E402
from tests.ardupilot.procs import DROP, stock_config_with  # noqa: E402


@pytest.mark.parametrize("kind", ["neural", "neural_bounded", "backstepping"])
@pytest.mark.parametrize("cruise_mps", [0.8, 2.0])
def test_each_kind_s_scoreboard_config_loads_and_reaches_its_cruise(
        tmp_path: Path, kind: str, cruise_mps: float) -> None:
    edits = {**_edits(cruise_mps, {"link.stream_rate_hz": 50.0}), **kind_edits(kind)}
    path = tmp_path / "neurotrack.yaml"
    path.write_text(stock_config_with(edits))
    config = load_config(path)  # refused if the cruise could not be reached
    assert config.controller.type == kind
    assert config.path.cruise_speed_mps == cruise_mps
    assert config.link.stream_rate_hz == 50.0  # the stock rate: negotiated by the daemon


def test_a_dropped_key_is_gone_and_nothing_else_changed() -> None:
    stock = yaml.safe_load((ROOT / "deploy" / "neurotrack.yaml").read_text())
    edited = yaml.safe_load(stock_config_with({"controller.k2": DROP}))
    assert "k2" not in edited["controller"]
    del stock["controller"]["k2"]
    assert edited == stock
