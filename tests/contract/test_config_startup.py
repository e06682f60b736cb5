"""A bad configuration stops `neurotrack run` with exit status 2, naming the dotted key,
before any link is touched: a real UDP socket stands where the link would send.
(Parsing and validation on their own are pure: tests/unit/test_config.py.)"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from neurotrack.service.cli import run as run_cli


@pytest.fixture
def listener() -> Iterator[socket.socket]:
    """A UDP socket the daemon's link would talk to, if it were (wrongly) opened."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    yield sock
    sock.close()


def _link_untouched(sock: socket.socket) -> bool:
    try:
        sock.recv(4096)
    except BlockingIOError:
        return True
    return False


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "neurotrack.yaml"
    path.write_text(text)
    return path


def _run(path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str]:
    status = run_cli.main("run", ["--config", str(path), *extra])
    return status, capsys.readouterr().err


CASES = {
    "wrong type": ("loop:\n  rate_hz: fast\n", "loop.rate_hz", "must be a number"),
    "out of range": ("loop:\n  rate_hz: 500\n", "loop.rate_hz", "must be <= 200"),
    "gain out of range": ("controller:\n  k2: -1\n", "controller.k2", "must be > 0, got -1"),
    "unknown key": ("safety:\n  pose_timeout: 0.3\n", "safety.pose_timeout",
                    "did you mean 'pose_timeout_s'"),
    "unknown section": ("limit:\n  max_speed_mps: 1\n", "limit", "did you mean 'limits'"),
    "unknown gain": ("controller:\n  type: backstepping\n  k2: 1\n", "controller.k2",
                     "unknown gain"),
    "unknown controller": ("controller:\n  type: neuronal\n", "controller.type",
                           "did you mean 'neural'"),
    "bad gcs url": ("link:\n  gcs_url: udpin:127.0.0.1:99999\n", "link.gcs_url",
                    "port must be a number 0..65535, got 99999"),
    "bad scheme": ("link:\n  gcs_url: http://x\n", "link.gcs_url", "unknown scheme 'http'"),
    "not a mapping": ("loop: 5\n", "loop", "must be a mapping"),
    "cruise above top speed": ("path:\n  cruise_speed_mps: 2\n", "path.cruise_speed_mps",
                               "<= limits.max_speed_mps"),
}


@pytest.mark.parametrize("case", CASES.values(), ids=list(CASES))
def test_each_kind_of_bad_setting_exits_2_naming_the_key_before_any_link_is_opened(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], listener: socket.socket,
        case: tuple[str, str, str]) -> None:
    text, key, message = case
    port = listener.getsockname()[1]
    path = _write(tmp_path, f"link:\n  url: udpout:127.0.0.1:{port}\n" + text
                  if not text.startswith("link:") else
                  text.replace("link:\n", f"link:\n  url: udpout:127.0.0.1:{port}\n"))
    status, err = _run(path, capsys, "--state-dir", str(tmp_path))
    assert status == 2
    assert f"{key}: " in err
    assert message in err
    assert _link_untouched(listener)
