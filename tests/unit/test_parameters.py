"""Tunable settings as MAVLink parameters: names, values, validation as the config, files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from neurotrack.service.config import Config, load_config
from neurotrack.service.errors import ConfigError
from neurotrack.service.parameters import (
    ParamRefusedError,
    ParamTable,
    load_saved,
    params_path,
    save_changes,
    shortest_float32,
)


def _config(tmp_path: Path, **overrides: object) -> Config:
    return load_config(None, {"storage.state_dir": str(tmp_path), **overrides})


def test_every_name_fits_a_mavlink_param_id_and_the_neural_gains_are_there(
        tmp_path: Path) -> None:
    table = ParamTable(_config(tmp_path))
    names = [p.name for p in table.params]
    assert all(len(n) <= 16 for n in names)
    assert len(set(names)) == len(names)
    assert {"CTRL_A", "CTRL_BD", "CTRL_K2", "CTRL_K3", "CTRL_TAU", "LIM_SPEED", "PATH_CRUISE",
            "PATH_TURN_R"} <= set(names)
    assert all(p.unit for p in table.params)


def test_each_tracker_type_shows_only_its_own_gains(tmp_path: Path) -> None:
    names = {p.name for p in ParamTable(_config(tmp_path, **{
        "controller.type": "backstepping"})).params if p.name.startswith("CTRL_")}
    assert names == {"CTRL_C1", "CTRL_C2", "CTRL_C3", "CTRL_TAU"}
    bounded = {p.name for p in ParamTable(_config(tmp_path, **{
        "controller.type": "neural_bounded"})).params}
    assert {"CTRL_AW", "CTRL_BW", "CTRL_BD"} <= bounded


def test_values_are_the_configs_and_a_gain_not_in_the_file_shows_its_default(
        tmp_path: Path) -> None:
    config = _config(tmp_path, **{"controller.k2": 7.0, "path.turn_radius_m": None})
    table = ParamTable(config)
    values = {p.name: v for p, v in table.values(config)}
    assert values["CTRL_K2"] == 7.0
    assert values["CTRL_K3"] == 2.0  # not in the config: the tracker's default
    assert values["PATH_TURN_R"] == 0.0  # null: the tightest the limits allow
    assert values["LIM_SPEED"] == config.limits.max_speed_mps


def test_a_value_in_range_is_taken_as_the_shortest_decimal_of_its_float32(
        tmp_path: Path) -> None:
    config = _config(tmp_path)
    table = ParamTable(config)
    param = table.find("PATH_CRUISE")
    assert param is not None
    wire = 0.6000000238418579  # 0.6 as float32, as PARAM_SET carries it
    new = table.apply(config, param, wire)
    assert new.path.cruise_speed_mps == 0.6
    assert shortest_float32(0.800000011920929) == 0.8


@pytest.mark.parametrize(("name", "value", "why"), [
    ("LIM_SPEED", 25.0, "limits.max_speed_mps: must be <= 20 m/s, got 25"),
    ("PATH_CRUISE", 1.5, "path.cruise_speed_mps: must be <= limits.max_speed_mps"),
    ("CTRL_K2", -1.0, "controller.k2: must be"),
    ("PATH_ARRIVE", 0.0, "path.arrival_tolerance_m: must be > 0"),
    ("PATH_LEAD", math.nan, "must be a finite number"),
])
def test_a_value_the_config_would_refuse_is_refused_naming_key_and_rule(
        tmp_path: Path, name: str, value: float, why: str) -> None:
    config = _config(tmp_path)
    table = ParamTable(config)
    param = table.find(name)
    assert param is not None
    with pytest.raises(ParamRefusedError, match=f"^{name}") as info:
        table.apply(config, param, value)
    assert why in str(info.value)


def test_bd_sets_both_bounds_so_they_stay_equal(tmp_path: Path) -> None:
    config = _config(tmp_path)
    table = ParamTable(config)
    param = table.find("CTRL_BD")
    assert param is not None
    new = table.apply(config, param, 4.0)
    assert dict(new.controller.gains)["b"] == dict(new.controller.gains)["d"] == 4.0


def test_zero_turn_radius_means_the_tightest(tmp_path: Path) -> None:
    config = _config(tmp_path)
    table = ParamTable(config)
    param = table.find("PATH_TURN_R")
    assert param is not None
    assert table.apply(config, param, 0.0).path.turn_radius_m is None
    assert table.apply(config, param, 2.0).path.turn_radius_m == 2.0


def test_saved_values_are_laid_over_the_config_at_start_up(tmp_path: Path) -> None:
    config = _config(tmp_path)
    save_changes(params_path(config), {"path.cruise_speed_mps": 0.5, "controller.k2": 6.0})
    loaded, saved = load_saved(config)
    assert loaded.path.cruise_speed_mps == 0.5
    assert dict(loaded.controller.gains)["k2"] == 6.0
    assert saved == {"controller.k2": 6.0, "path.cruise_speed_mps": 0.5}
    assert not params_path(config).with_name("params.json.tmp").exists()


def test_no_file_leaves_the_config_as_it_is(tmp_path: Path) -> None:
    config = _config(tmp_path)
    assert load_saved(config) == (config, {})


@pytest.mark.parametrize(("text", "why"), [
    ("{not json", "not valid JSON"),
    ('{"values": {}}', "not a parameter file"),
    ('{"format": 1, "values": {"limits.max_speed_mps": 99}}',
     "limits.max_speed_mps: must be <= 20"),
    ('{"format": 1, "values": {"path.cruise": 0.5}}', "path.cruise: unknown key"),
])
def test_an_unusable_file_stops_start_up_with_an_error_naming_it(
        tmp_path: Path, text: str, why: str) -> None:
    config = _config(tmp_path)
    params_path(config).write_text(text)
    with pytest.raises(ConfigError) as info:
        load_saved(config)
    assert str(params_path(config)) in str(info.value)
    assert why in str(info.value)


def test_a_file_written_is_what_is_read_back(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "params.json"
    save_changes(path, {"limits.max_speed_mps": 0.9})
    assert json.loads(path.read_text()) == {"format": 1,
                                            "values": {"limits.max_speed_mps": 0.9}}


def test_the_docs_table_lists_every_parameter_as_the_code_defines_it() -> None:
    from neurotrack.service.parameters import params_for

    from neurotrack.controllers import TRACKER_KINDS

    text = (Path(__file__).resolve().parents[2] / "docs" / "MAVLINK.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if len(cells) == 5 and cells[0].startswith("`") and cells[0][1:-1].isupper():
            rows[cells[0].strip("`")] = cells
    defined = {p.name: p for kind in TRACKER_KINDS for p in params_for(kind)}
    assert set(rows) == set(defined)
    for name, param in defined.items():
        _, keys, unit, _, applies = rows[name]
        assert keys == ", ".join(f"`{k}`" for k in param.keys), name
        assert (unit, applies) == (param.unit, param.applies), name
