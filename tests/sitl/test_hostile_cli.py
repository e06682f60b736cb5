"""Every entry point given hostile files or arguments exits 2 with a one-line reason
and no traceback, quickly (issue 10, finding 8). Real processes, real files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.sitl

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def hostile_files(folder: Path) -> dict[str, Path]:
    files = {
        "binary": (folder / "binary.yaml", bytes(range(256)) * 4),
        "deep": (folder / "deep.yaml", b"frame: local\nwaypoints: " + b"[" * 3000 + b"]" * 3000),
        "digits": (folder / "digits.yaml", b"loop:\n  rate_hz: " + b"9" * 5000 + b"\n"),
        "laughs": (folder / "laughs.yaml", "\n".join(
            ["a0: &a0 [" + ", ".join(["lol"] * 9) + "]"]
            + [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 10)]
            + ["loop:\n  rate_hz: *a9"]).encode()),
    }
    for path, data in files.values():
        path.write_bytes(data)
    return {name: path for name, (path, _) in files.items()}


CASES = [
    ("run --config {zero}", "larger than 1 MB"),
    ("run --config {digits}", "cannot be read"),
    ("run --config {laughs}", "values"),
    ("run --config {binary}", "not a text config file"),
    ("upload {zero} --format wpl", "larger than 10 MB"),
    ("upload {deep}", "bad YAML"),
    ("upload {binary}", "not a text mission file"),
    ("upload " + str(EXAMPLES / "square_local.csv") + " --signing-key {zero}", "larger than 1024"),
    ("status --signing-key {zero}", "larger than 1024"),
    ("mission set-current -1", "0..65535"),
    ("mission set-current 1e23", "0..65535"),
    ("sim --faults {zero}", "larger than 1 MB"),
    ("simulate {binary}", "not a text scenario file"),
    ("simulate {zero}", "larger than 1 MB"),
    ("run --link udpin:127.0.0.1:\uff11\uff12\uff13", "not allowed"),
    ("run --link udpin:[::1:1", "not supported"),
]


@pytest.mark.parametrize(("command", "reason"), CASES, ids=[c for c, _ in CASES])
def test_hostile_input_exits_2_with_a_reason_and_no_traceback(
        tmp_path: Path, command: str, reason: str) -> None:
    files = {name: str(path) for name, path in hostile_files(tmp_path).items()}
    argv = command.format(zero="/dev/zero", **files).split(" ")
    proc = subprocess.run([sys.executable, "-m", "neurotrack", *argv], capture_output=True,
                          text=True, timeout=60, check=False, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert reason in proc.stderr
    assert len(proc.stderr) < 2000
