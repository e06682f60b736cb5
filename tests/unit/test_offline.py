"""``neurotrack simulate``: scenario files checked by key, metrics printed and written."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from neurotrack.sim.offline import CSV_COLUMNS, RESULT_KEYS, main
from neurotrack.sim.scenario import ScenarioError, load_scenarios

ROOT = Path(__file__).resolve().parents[2]

STRAIGHT = """\
name: straight
dt: 0.01
duration: 10
start: [0, 3.2, 0]
reference:
  type: line
  start: [0, 5, 0]
  speed: 1.0
controller: {type: neural, A: 5, B: 3, D: 3, k2: 5, k3: 2, tau: 0.5}
rover: {ideal: true}
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return path


def _run(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main("simulate", [str(_write(tmp_path, text))])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("dt: 0.01\n", "", "dt: missing (required)"),
        ("name: straight\n", "", "name: missing (required)"),
        ("rover: {ideal: true}\n", "rover: {ideal: true}\nspeedlimit: 3\n", "speedlimit: unknown"),
        ("  speed: 1.0\n", "  speed: 1.0\n  sped: 2\n", "reference.sped: unknown key"),
        ("dt: 0.01", "dt: fast", "dt: must be a number, got 'fast'"),
        ("dt: 0.01", "dt: 1e-2", "write 1.0e-2"),
        ("dt: 0.01", "dt: -0.01", "dt: must be > 0, got -0.01"),
        ("duration: 10", "duration: 0", "duration: must be > 0"),
        ("start: [0, 3.2, 0]", "start: [0, 3.2]", "start: must be [x, y, theta]"),
        ("type: neural", "type: fuzzy",
         "controller.type: must be one of neural, neural_bounded, backstepping"),
        ("k2: 5,", "k2: -5,", "controller: tracker 'neural': gain k2 must be > 0"),
        ("B: 3,", "B: 4,", "gains B and D must be equal"),
        ("A: 5,", "A: 5, c1: 3,", "controller.c1: unknown key"),
        ("type: line", "type: spiral", "reference.type: must be one of line, circle, waypoints"),
        ("  speed: 1.0\n", "", "reference.speed: missing (required)"),
        ("{ideal: true}", "{ideal: true, lag_k: 5}", "rover.lag_k: contradicts rover.ideal"),
        ("{ideal: true}", "{lag_k: -1}", "rover.lag_k: must be > 0"),
        ("{ideal: true}", "{ideal: true}\ngovernor: {max_lead: 2}", "governor: only applies"),
        ("reference:", "reference: [\n", "invalid YAML"),
    ],
)
def test_malformed_scenario_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, message: str
) -> None:
    assert old in STRAIGHT
    status, out, err = _run(tmp_path, STRAIGHT.replace(old, new, 1), capsys)
    assert status == 2
    assert message in err
    assert out == ""


def test_bad_yaml_syntax_names_the_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, _, err = _run(tmp_path, STRAIGHT.replace("dt: 0.01", "dt: [0.01"), capsys)
    assert status == 2
    assert "line 3" in err or "line 4" in err


def test_every_problem_is_reported_at_once(tmp_path: Path) -> None:
    text = STRAIGHT.replace("dt: 0.01", "dt: -1").replace("duration: 10", "duration: x")
    with pytest.raises(ScenarioError) as info:
        load_scenarios(_write(tmp_path, text))
    assert "dt: must be > 0" in str(info.value)
    assert "duration: must be a number" in str(info.value)
    assert "scenario 0 ('straight')" in str(info.value)


def test_bad_waypoints_are_named(tmp_path: Path) -> None:
    text = STRAIGHT.replace(
        "  type: line\n  start: [0, 5, 0]\n", "  type: waypoints\n  points: [[0, 0], [3, x]]\n"
    )
    with pytest.raises(ScenarioError, match=r"reference.points\[1\]: must be \[x, y\]"):
        load_scenarios(_write(tmp_path, text))
    line = "  type: line\n  start: [0, 5, 0]\n"
    text = STRAIGHT.replace(line, "  type: waypoints\n  points: [[0, 0]]\n")
    with pytest.raises(ScenarioError, match=r"reference\.points: a waypoint path needs at least 2"):
        load_scenarios(_write(tmp_path, text))


def test_duplicate_names_in_a_list_are_rejected(tmp_path: Path) -> None:
    text = "- " + STRAIGHT.replace("\n", "\n  ").rstrip() + "\n"
    with pytest.raises(ScenarioError, match="duplicate scenario name"):
        load_scenarios(_write(tmp_path, text + text))


def test_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main("simulate", [str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_valid_file_prints_a_table_and_writes_json_and_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = _write(tmp_path, STRAIGHT)
    out_json, out_csv = tmp_path / "m.json", tmp_path / "t.csv"
    assert main("simulate", [str(scenario), "--json", str(out_json), "--csv", str(out_csv)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:2] == ["scenario", "controller"]
    assert table[2].split()[:2] == ["straight", "neural"]
    records = json.loads(out_json.read_text())
    assert isinstance(records, list)
    assert len(records) == 1
    rec = records[0]
    assert list(rec)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
    assert rec["name"] == "straight"
    assert rec["controller"] == "neural"
    assert rec["v_cmd_0"] == 0.0
    assert rec["v_jump_0"] == 0.0
    for key in RESULT_KEYS[2:-2]:
        assert math.isfinite(rec[key]), key
    assert rec["settle_time_s"] is None or rec["settle_time_s"] > 0.0
    assert len(rec["final_pose"]) == 3
    # The straight line is tracked: the robot ends on y = 5, near the desired x = 10.
    assert rec["final_pose"][1] == pytest.approx(5.0, abs=0.05)
    assert rec["final_pos_error_m"] < 0.05
    with out_csv.open() as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 1 + 1001
    assert float(rows[-1][1]) == pytest.approx(10.0)


def test_shipped_example_scenarios_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("paper.yaml", "waypoints.yaml"):
        out_json = tmp_path / f"{name}.json"
        scenario = ROOT / "docs" / "scenarios" / name
        status = main("simulate", [str(scenario), "--json", str(out_json)])
        assert status == 0, capsys.readouterr().err
        records = json.loads(out_json.read_text())
        assert all(set(RESULT_KEYS) <= set(r) for r in records)
    waypoint_runs = json.loads((tmp_path / "waypoints.yaml.json").read_text())
    for rec in waypoint_runs:  # every run ends at the last waypoint, stopped there
        assert math.hypot(rec["final_pose"][0] - 0.0, rec["final_pose"][1] - 4.0) < 0.3


def test_governor_keeps_a_turned_round_rover_close_to_its_reference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = """\
name: {name}
dt: 0.02
duration: 40
start: [-1, -2, 3.0]
reference: {{type: waypoints, points: [[0, 0], [15, 0], [15, 10]], speed: 1.0}}
controller: {{type: neural, k2: 3, k3: 3, tau: 0}}
rover: {{lag_k: 5, max_speed: 1.5, max_accel: 1.0, max_yaw_rate: 1.2}}
"""
    text = "- " + base.format(name="free").replace("\n", "\n  ").rstrip() + "\n"
    governed = base.format(name="governed") + "governor: {max_lead: 1.5}\n"
    text += "- " + governed.replace("\n", "\n  ").rstrip() + "\n"
    out_json = tmp_path / "g.json"
    assert main("simulate", [str(_write(tmp_path, text)), "--json", str(out_json)]) == 0
    runs = {r["name"]: r for r in json.loads(out_json.read_text())}
    # The free reference runs on while the rover turns round; the governed one waits.
    assert runs["governed"]["max_pos_error_m"] < runs["free"]["max_pos_error_m"]
    assert runs["governed"]["max_pos_error_m"] < 1.5 + math.hypot(1, 2) + 0.1


def test_figures_option_writes_one_png_per_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "figs"
    assert main("simulate", [str(_write(tmp_path, STRAIGHT)), "--figures", str(out)]) == 0
    capsys.readouterr()
    png = (out / "straight.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    assert len(png) > 20_000
