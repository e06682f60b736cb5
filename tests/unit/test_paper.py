"""``neurotrack paper``: the paper's three scenarios plus the lag variant, metrics and figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from neurotrack.sim.offline import RESULT_KEYS
from neurotrack.sim.offline import main as simulate_main
from neurotrack.sim.paper import PRIMARY, main

ROOT = Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def records(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    out = tmp_path_factory.mktemp("paper") / "paper.json"
    assert main("paper", ["--json", str(out), "--no-figures"]) == 0
    data = json.loads(out.read_text())
    assert isinstance(data, list)
    return {rec["name"]: rec for rec in data}


def test_json_holds_the_three_paper_scenarios_and_the_lag_variant(
    records: dict[str, dict[str, object]],
) -> None:
    assert set(PRIMARY) == {"straight", "circle", "circle_backstepping", "circle_lag"}
    assert set(PRIMARY) <= set(records)
    for rec in records.values():
        assert list(rec)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
        pose = rec["final_pose"]
        assert isinstance(pose, list)
        assert len(pose) == 3
    assert records["circle_backstepping"]["controller"] == "backstepping"
    assert records["circle"]["controller"] == "neural"


def test_neural_starts_from_zero_and_backstepping_jumps_to_ten(
    records: dict[str, dict[str, object]],
) -> None:
    for name in ("straight", "circle", "circle_lag", "circle_from_pose"):
        assert records[name]["v_cmd_0"] == 0.0
        assert records[name]["v_jump_0"] == 0.0
    # eq 26 at t = 0: c1 eD = 10 * 1 m (robot (0, -0.6, 0), desired point (1, 0)).
    assert records["circle_backstepping"]["v_cmd_0"] == pytest.approx(10.0)
    assert records["circle_from_pose_backstepping"]["v_cmd_0"] == pytest.approx(10.0)


def test_every_paper_run_converges(records: dict[str, dict[str, object]]) -> None:
    for name, rec in records.items():
        if name.startswith("straight_jump"):
            continue  # 4 s after a 1.1 m jump; see the next test
        final = rec["final_pos_error_m"]
        assert isinstance(final, float)
        assert final < 0.01, name
        assert rec["settle_time_s"] is not None, name


def test_neural_commands_stay_bounded_by_the_neuron_and_the_desired_speed(
    records: dict[str, dict[str, object]],
) -> None:
    # |vc| <= |vs| + vd <= B + vd = 3 + 1 (eqs 9, 10), whatever the error.
    for name in ("straight", "circle", "circle_lag", "circle_from_pose"):
        peak = records[name]["max_abs_v_cmd"]
        assert isinstance(peak, float)
        assert peak <= 4.0


def test_sudden_error_makes_backstepping_jump_but_not_the_neural_speed(
    records: dict[str, dict[str, object]],
) -> None:
    # The desired point jumps 1 m ahead at 6 s: eq 26 steps v by c1 * 1 m = 10 m/s in one
    # 0.01 s period; the neuron integrates the step, so the neural v changes smoothly.
    neural, backstepping = records["straight_jump"], records["straight_jump_backstepping"]
    assert neural["max_abs_dv_dt"] < 5.0
    assert backstepping["max_abs_dv_dt"] > 900.0
    # The lateral part of the jump (0.5 m) steps w for both laws: k2 vd eL is proportional.
    assert neural["max_abs_dw_dt"] > 200.0


def test_shipped_paper_yaml_matches_the_paper_command(
    records: dict[str, dict[str, object]], tmp_path: Path
) -> None:
    out = tmp_path / "yaml.json"
    scenario = ROOT / "docs" / "scenarios" / "paper.yaml"
    assert simulate_main("simulate", [str(scenario), "--json", str(out)]) == 0
    for rec in json.loads(out.read_text()):
        assert rec == records[rec["name"]]


def test_figures_are_written_as_png(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    assert main("paper", ["--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    expected = {f"paper_{n}.png" for n in PRIMARY} | {"paper_circle_comparison.png"}
    assert expected <= set(names)
    for name in names:
        data = (tmp_path / name).read_bytes()
        assert data.startswith(PNG_MAGIC)
        assert len(data) > 20_000  # four panels of lines, not an empty canvas


def test_lag_variant_is_slower_to_settle_than_ideal_actuators(
    records: dict[str, dict[str, object]],
) -> None:
    ideal, lagged = records["circle"]["settle_time_s"], records["circle_lag"]["settle_time_s"]
    assert isinstance(ideal, float)
    assert isinstance(lagged, float)
    assert lagged > ideal
    assert math.isfinite(lagged)


def test_backstepping_reaches_the_circle_first_in_both_readings(
    records: dict[str, dict[str, object]],
) -> None:
    """docs/PAPER.md: the paper's "tracks the circle quicker" is not borne out."""
    for neural, backstepping in (("circle", "circle_backstepping"),
                                 ("circle_from_pose", "circle_from_pose_backstepping")):
        n_on, b_on = records[neural]["path_reached_s"], records[backstepping]["path_reached_s"]
        assert isinstance(n_on, float)
        assert isinstance(b_on, float)
        assert b_on < n_on


def test_large_error_bounds_the_neural_speed_but_not_its_turn_rate(tmp_path: Path) -> None:
    """docs/PAPER.md and docs/scenarios/large_error.yaml: 100 m initial error."""
    out = tmp_path / "large.json"
    scenario = ROOT / "docs" / "scenarios" / "large_error.yaml"
    assert simulate_main("simulate", [str(scenario), "--json", str(out)]) == 0
    runs = {r["name"]: r for r in json.loads(out.read_text())}
    neural, backstepping = runs["large_error_neural"], runs["large_error_backstepping"]
    assert neural["max_abs_v_cmd"] <= 3.0 + 1.0  # B + vd
    assert backstepping["max_abs_v_cmd"] > 100.0
    assert neural["max_abs_w_cmd"] > 100.0  # k2 vd e_L is not bounded
    assert neural["final_pos_error_m"] > 10.0  # the sampled loop broke down
    assert backstepping["final_pos_error_m"] < 0.01
    for name in ("large_error_neural_limited", "large_error_backstepping_limited"):
        assert runs[name]["final_pos_error_m"] < 0.01


def test_a_tuned_neural_gain_settles_the_lagged_circle_within_1_2x_backstepping_without_a_jump(
    tmp_path: Path,
) -> None:
    """docs/PAPER.md "Settling" and docs/scenarios/settling.yaml (issue 13 item 4)."""
    out = tmp_path / "settling.json"
    assert simulate_main("simulate", [str(ROOT / "docs" / "scenarios" / "settling.yaml"),
                                      "--json", str(out)]) == 0
    runs = {rec["name"]: rec for rec in json.loads(out.read_text())}
    fast = runs["settle_neural_fast"]
    for baseline in ("settle_backstepping_paper", "settle_backstepping_fastest"):
        assert fast["settle_time_s"] <= 1.2 * runs[baseline]["settle_time_s"], baseline
    # No velocity jump: from rest on, v never changes faster than the rover's 1 m/s^2.
    assert fast["v_jump_0"] / 0.01 <= 1.0
    assert fast["max_abs_dv_dt"] <= 1.0
    assert runs["settle_backstepping_paper"]["v_jump_0"] == pytest.approx(10.0)
    # Within both of the rover's acceleration limits, the tuned sets still keep pace
    # with the paper's backstepping.
    for name in ("settle_neural_tuned", "settle_neural_bounded_tuned"):
        rec = runs[name]
        assert rec["max_abs_dv_dt"] <= 1.0, name
        assert rec["max_abs_dw_dt"] <= 4.0, name
        assert rec["settle_time_s"] <= 1.2 * runs["settle_backstepping_paper"]["settle_time_s"]
