"""`neurotrack plot` tells the two log kinds apart by header, draws both, and refuses the rest."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from neurotrack.sim.logfiles import (
    GROUNDTRUTH_COLUMNS,
    RUNLOG_COLUMNS,
    LogFormatError,
    detect_kind,
    read_log,
)

from neurotrack.cli import main as neurotrack_main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_GT_HEADER = (",".join(GROUNDTRUTH_COLUMNS) + "\n").encode()


def _write_groundtruth(path: Path, rows: int = 200) -> Path:
    """A rover driving a unit circle at 1 m/s, as `neurotrack sim --log` writes it."""
    lines = [",".join(GROUNDTRUTH_COLUMNS)]
    for i in range(rows):
        t = 0.05 * i
        lines.append(
            f"{t:.3f},{math.cos(t):.4f},{math.sin(t):.4f},{t + math.pi / 2:.4f},"
            f"1.0,1.0,1.0,1.0,GUIDED,1"
        )
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_runlog(path: Path, rows: int = 120) -> Path:
    """A run log that starts without a pose or reference (empty fields), then tracks."""
    lines = [",".join(RUNLOG_COLUMNS)]
    for i in range(rows):
        t = 0.02 * i
        if i < 10:
            fields = [f"{t:.3f}", "idle"] + [""] * (len(RUNLOG_COLUMNS) - 5) + ["0", "0", "0.0001"]
        else:
            x = 0.1 * i
            fields = [
                f"{t:.3f}", "tracking", f"{x:.3f}", "0.05", "0.0", "0.01", f"{x + 0.1:.3f}",
                "0.0", "0.0", "1.0", "0.0", "0.1", "-0.05", "0.0", "0.05", "0.9", "0.1",
                "0.0002", "0.0001",
            ]
        assert len(fields) == len(RUNLOG_COLUMNS)
        lines.append(",".join(fields))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_headers_tell_the_two_logs_apart() -> None:
    assert detect_kind(GROUNDTRUTH_COLUMNS) == "groundtruth"
    assert detect_kind(RUNLOG_COLUMNS) == "runlog"
    assert detect_kind(("t", "x", "y")) is None


def test_run_log_empty_fields_read_as_nan_and_states_as_text(tmp_path: Path) -> None:
    log = read_log(_write_runlog(tmp_path / "run.csv"))
    assert log.kind == "runlog"
    assert log.rows == 120
    assert np.isnan(log.col("pose_x")[0])
    assert log.col("pose_x")[20] == pytest.approx(2.0)
    assert log.texts["state"][0] == "idle"
    assert log.texts["state"][-1] == "tracking"


def test_plot_of_a_simulator_log_writes_a_png(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _write_groundtruth(tmp_path / "truth.csv")
    out = tmp_path / "figs" / "truth.png"
    assert neurotrack_main(["plot", str(log), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert str(out) in capsys.readouterr().out


def test_plot_of_a_run_log_writes_a_png_next_to_it_by_default(tmp_path: Path) -> None:
    log = _write_runlog(tmp_path / "run-20260101T000000Z.csv")
    assert neurotrack_main(["plot", str(log)]) == 0
    assert log.with_suffix(".png").read_bytes()[:8] == PNG_MAGIC


def test_a_csv_that_is_neither_log_is_refused_with_its_header_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.csv"
    other.write_text("time,lat,lon\n0,1,2\n")
    assert neurotrack_main(["plot", str(other)]) == 2
    err = capsys.readouterr().err
    assert "other.csv" in err
    assert "time,lat,lon" in err
    assert "neither a daemon run log" in err
    assert not other.with_suffix(".png").exists()


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"", "empty file"),
        (_GT_HEADER, "no rows"),
        (_GT_HEADER + b"0,1,2\n", "line 2: 3 fields"),
        (_GT_HEADER + b"0,1,two,0,0,0,0,0,GUIDED,1\n", "column 'y': 'two'"),
        (PNG_MAGIC + b"\x00\x00\xff\xfe", "cannot read"),
    ],
    ids=["empty", "header-only", "short-row", "not-a-number", "binary"],
)
def test_broken_logs_get_a_clear_error_and_a_nonzero_exit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, expected: str
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_bytes(content)
    assert neurotrack_main(["plot", str(bad)]) == 2
    assert expected in capsys.readouterr().err


def test_several_logs_each_get_a_png_and_a_bad_one_does_not_stop_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good_run = _write_runlog(tmp_path / "run-1.csv")
    bad = tmp_path / "run-2.csv"
    bad.write_text("time,lat,lon\n0,1,2\n")
    good_truth = _write_groundtruth(tmp_path / "truth.csv")
    assert neurotrack_main(["plot", str(good_run), str(bad), str(good_truth)]) == 2
    assert good_run.with_suffix(".png").read_bytes()[:8] == PNG_MAGIC
    assert good_truth.with_suffix(".png").read_bytes()[:8] == PNG_MAGIC
    assert not bad.with_suffix(".png").exists()
    assert "run-2.csv" in capsys.readouterr().err


def test_output_name_with_several_logs_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _write_runlog(tmp_path / "a.csv")
    b = _write_runlog(tmp_path / "b.csv")
    assert neurotrack_main(["plot", str(a), str(b), "-o", str(tmp_path / "x.png")]) == 2
    assert "single LOG" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_an_output_that_is_not_png_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = _write_runlog(tmp_path / "a.csv")
    assert neurotrack_main(["plot", str(a), "-o", str(tmp_path / "x.svg")]) == 2
    assert "must end in .png" in capsys.readouterr().err


def test_a_missing_file_is_an_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert neurotrack_main(["plot", str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["groundtruth", "runlog"])
def test_without_matplotlib_plot_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    kind: str,
) -> None:
    # A None entry in sys.modules makes the import fail as if the package were absent.
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    writer = _write_groundtruth if kind == "groundtruth" else _write_runlog
    log = writer(tmp_path / f"{kind}.csv")
    assert neurotrack_main(["plot", str(log)]) == 3
    err = capsys.readouterr().err
    assert "pip install" in err
    assert "neurotrack[plot]" in err
    assert not log.with_suffix(".png").exists()


def test_a_run_log_that_never_tracked_is_refused_as_having_nothing_to_plot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _write_runlog(tmp_path / "idle.csv", rows=10)  # the first 10 rows are idle
    assert neurotrack_main(["plot", str(log)]) == 2
    assert "never tracked a mission" in capsys.readouterr().err
    assert not log.with_suffix(".png").exists()


def test_a_run_log_becomes_a_trajectory_of_its_tracking_ticks(tmp_path: Path) -> None:
    from neurotrack.sim.plot_cli import runlog_trajectory

    run = runlog_trajectory(read_log(_write_runlog(tmp_path / "run.csv")))
    assert len(run.t) == 110  # the 10 idle rows without pose or reference are left out
    assert run.t[0] == 0.0
    assert run.dt_s == pytest.approx(0.02)
    assert run.desired[0, 0] == pytest.approx(1.1)
    assert run.error[0].tolist() == pytest.approx([0.1, -0.05, 0.0])


def test_read_log_error_is_a_value_error_naming_the_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text(",".join(RUNLOG_COLUMNS) + "\n" + ",".join(["x"] * len(RUNLOG_COLUMNS)) + "\n")
    with pytest.raises(LogFormatError, match=r"line 2: column 't': 'x' is not a number"):
        read_log(bad)


def _write_square_run(path: Path, idle_s: float = 2.0) -> Path:
    """A counter-clockwise lap (heading 0 -> 2 pi, crossing 0 with noise at both ends),
    with an idle stretch (no pose, no reference) and then rows missing altogether."""
    lines = [",".join(RUNLOG_COLUMNS)]
    rng = np.random.default_rng(1)
    t = 0.0
    for i in range(800):
        t += 0.02
        if 300 <= i < 300 + int(idle_s / 0.02):  # an idle period: empty fields
            lines.append(",".join([f"{t:.3f}", "idle"] + [""] * (len(RUNLOG_COLUMNS) - 5)
                                  + ["0", "0", "0.0001"]))
            continue
        if 650 <= i < 700:  # rows that never made it into the log (1 s)
            continue
        heading = 2 * math.pi * i / 799 + rng.normal(0.0, 0.02)
        theta = math.remainder(heading, 2 * math.pi)  # as the daemon logs it: (-pi, pi]
        x, y = math.cos(heading - math.pi / 2), 1 + math.sin(heading - math.pi / 2)
        lines.append(",".join([
            f"{t:.3f}", "tracking", f"{x:.4f}", f"{y:.4f}", f"{theta:.4f}", "0.01",
            f"{x:.4f}", f"{y:.4f}", f"{theta:.4f}", "0.5", "0.5", "0.0", "0.0", "0.0", "0.0",
            "0.5", "0.5", "0.0002", "0.0001"]))
    path.write_text("\n".join(lines) + "\n")
    return path


def _segments(values: np.ndarray) -> list[np.ndarray]:
    """The runs of finite values between NaN breaks."""
    breaks = np.flatnonzero(np.isnan(values))
    return [seg for seg in np.split(values, breaks) if np.isfinite(seg).any()]


def test_run_log_heading_is_unwrapped_and_lines_break_at_idle_and_missing_rows(
        tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from neurotrack.sim.figures import tracking_plot
    from neurotrack.sim.plot_cli import runlog_trajectory

    run = runlog_trajectory(read_log(_write_square_run(tmp_path / "run.csv")))
    fig = tracking_plot(run, "run", heading="unwrapped")
    ax_a, ax_b, _, ax_d = fig.axes[:4]
    theta = np.asarray(ax_d.lines[0].get_ydata(), dtype=float)
    finite = theta[np.isfinite(theta)]
    assert np.ptp(finite) > 6.0  # the whole lap is there ...
    for seg in _segments(theta):  # ... drawn as lines with no 2 pi jumps (no bars)
        line = seg[np.isfinite(seg)]
        assert np.max(np.abs(np.diff(line))) < 0.2
    assert len(_segments(theta)) == 3  # broken at the idle period and at the missing rows
    v_line = np.asarray(ax_b.lines[0].get_ydata(), dtype=float)
    assert len(_segments(v_line)) == 3
    robot_x = np.asarray(ax_a.lines[2].get_xdata(), dtype=float)  # [0], [1]: the reference
    assert len(_segments(robot_x)) == 3


def test_paper_runs_keep_the_paper_heading_and_have_no_breaks(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from neurotrack.sim.figures import gap_rows, tracking_plot
    from neurotrack.sim.plot_cli import runlog_trajectory

    run = runlog_trajectory(read_log(_write_square_run(tmp_path / "run.csv", idle_s=0.0)))
    assert gap_rows(run.t).size == 1  # only the missing rows
    theta = np.asarray(tracking_plot(run, "run").axes[3].lines[0].get_ydata(), dtype=float)
    finite = theta[np.isfinite(theta)]
    assert finite.min() >= 0.0
    assert finite.max() < 2 * math.pi  # the paper's [0, 2 pi) over a full turn
