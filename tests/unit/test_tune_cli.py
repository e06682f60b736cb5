"""``neurotrack tune``'s pure parts: argument checks, the config snippet, throttled progress.

(The command end to end, as a process: tests/sitl/test_tune_process.py.)
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from neurotrack.service.config import load_config
from neurotrack.sim import tune
from neurotrack.sim.tune_missions import build_missions

from neurotrack.cli import COMMANDS
from neurotrack.rover import RoverLimits
from neurotrack.tuning import Scores, TuneResult


@pytest.mark.parametrize(("args", "message"), [
    (["--max-speed", "0"], "--max-speed must be a finite number > 0, got 0"),
    (["--lag-k", "-1"], "--lag-k must be a finite number >= 0, got -1"),
    (["--speed", "2", "--max-speed", "1"], "--speed 2 m/s is above the rover's --max-speed"),
    (["--samples", "0"], "--samples must be >= 1, got 0"),
    (["--kinds", "neural,pid"], "--kinds: unknown kind(s) pid"),
    (["--missions", "spiral"], "--missions: unknown mission(s) spiral"),
    (["--pose-rate", "nan"], "--pose-rate must be a finite number > 0"),
])
def test_bad_input_exits_2_with_a_message_naming_the_flag(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str],
) -> None:
    assert tune.main("tune", args) == tune.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert message in err
    assert err.startswith("neurotrack tune: ")


def test_an_unknown_flag_exits_2_and_help_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert tune.main("tune", ["--samplez", "3"]) == tune.EXIT_BAD_INPUT
    assert tune.main("tune", ["--help"]) == tune.EXIT_OK
    out = capsys.readouterr().out
    for flag in ("--max-speed", "--max-accel", "--max-yaw-rate", "--max-yaw-accel", "--lag-k",
                 "--pose-noise-m", "--pose-noise-deg", "--pose-rate", "--objective", "--plot"):
        assert flag in out
    assert "tune" in COMMANDS


def _result(kind: str, gains: dict[str, float], feasible: bool = True) -> TuneResult:
    arrays = {k: np.array([v]) for k, v in gains.items()}
    one = np.ones(1)
    scores = Scores(kind, arrays, one, np.zeros(1, dtype=np.int64), one, one, one, one,
                    np.array([feasible]))
    return TuneResult(scores, 0, feasible)


def test_the_snippet_is_a_controller_section_the_daemon_loads_unchanged(tmp_path: Path) -> None:
    args = tune._parser("tune").parse_args([])
    gains = {"a": 1.55, "b": 0.726, "d": 0.726, "k2": 3.03, "k3": 1.83, "a_w": 9.47,
             "b_w": 0.914, "tau_s": 1.6}
    snippet = tune.config_snippet("neural_bounded", _result("neural_bounded", gains), args)
    path = tmp_path / "neurotrack.yaml"
    path.write_text(snippet + "\n")
    config = load_config(path)
    assert config.controller.type == "neural_bounded"
    assert config.controller.gains_dict() == gains
    infeasible = tune.config_snippet("neural", _result("neural", {"k2": 2.0}, False), args)
    assert "NOT within its limits" in infeasible


def test_the_best_kind_is_a_feasible_one_before_a_faster_infeasible_one() -> None:
    fast = _result("backstepping", {"c1": 1.0}, feasible=False)
    slow = _result("neural", {"k2": 1.0})
    slow.scores.rms_m[0] = 5.0
    assert tune.overall_best({"backstepping": fast, "neural": slow}, "rms") == "neural"


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_throttled_and_always_shows_the_end() -> None:
    now = [0.0]
    stream = io.StringIO()
    progress = tune.Progress(stream, clock=lambda: now[0])
    progress.start("neural")
    for k in range(1, 101):  # 100 updates over 10 s: a log gets one line per 5 s
        now[0] = k * 0.1
        progress(k, 100)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3  # the first, the one at 5.1 s, and 100 %
    assert lines[-1].startswith("tune: neural 100.0 %")
    tty = _Tty()
    on_terminal = tune.Progress(tty, clock=lambda: now[0])
    on_terminal.start("x")
    on_terminal(1, 2)
    on_terminal(2, 2)
    assert tty.getvalue() == ("\rtune: x  50.0 % (0.0 of 0.0 M robot-steps)"
                              "\rtune: x 100.0 % (0.0 of 0.0 M robot-steps)\n")


def test_the_missions_fit_the_rover() -> None:
    limits = RoverLimits(1.0, 1.0, 0.5, 3.0)
    line, circle, square, paper = build_missions(["line", "circle", "square", "paper_circle"],
                                                 0.8, limits, 0.5)
    assert circle.reference.sample(0.0).w == pytest.approx(0.25)  # half of 0.5 rad/s
    assert square.duration_s > 30.0
    assert max(abs(square.reference.sample(0.1 * k).w) for k in range(400)) <= 0.25 + 1e-9
    assert (paper.start.x, paper.start.y) == (0.0, -0.6)
    assert line.max_speed_mps == 0.8
