"""`neurotrack upload` against the running daemon (with the simulator beside it).

The daemon (`neurotrack run`) and the simulator (`neurotrack sim`) run as real
processes on free loopback ports; uploads go through the real CLI. Lossy runs
put a seeded UDP proxy that drops datagrams in both directions between the CLI
and the daemon.
"""

from __future__ import annotations

import contextlib
import io
import os
import random
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import pytest
from neurotrack.service.cli import upload as upload_cli
from neurotrack.service.mission.files import read_waypoint_file
from neurotrack.service.mission.model import Mission
from neurotrack.service.mission.store import MissionStore

from neurotrack.link.geodesy import latlon_to_enu

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "docs" / "examples"
SIM_HOME = (-35.363262, 149.165237)  # the simulator's default home = EKF origin


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class DaemonRig:
    """The daemon and the simulator as processes, on free loopback ports."""

    def __init__(self, folder: Path, *, with_sim: bool = True,
                 signing_key: Path | None = None, config: str = "") -> None:
        self.folder = folder
        self.signing_key = signing_key
        self.config = config
        self.state_dir = folder / "state"
        self.ap_port = free_udp_port()
        self.gcs_port = free_udp_port()
        self.with_sim = with_sim
        self.procs: list[subprocess.Popen[bytes]] = []

    @property
    def to(self) -> str:
        return f"udpout:127.0.0.1:{self.gcs_port}"

    @property
    def store(self) -> MissionStore:
        return MissionStore(self.state_dir / "mission.json")

    def start(self) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        run = [sys.executable, "-m", "neurotrack", "run", "--link",
               f"udpin:127.0.0.1:{self.ap_port}", "--gcs", f"udpin:127.0.0.1:{self.gcs_port}",
               "--state-dir", str(self.state_dir), "--log-level", "info"]
        sim = [sys.executable, "-m", "neurotrack", "sim", "--mavlink",
               f"udpout:127.0.0.1:{self.ap_port}"]
        config = self.config
        if self.signing_key is not None:
            config += f"link:\n  signing_key_path: {self.signing_key}\n"
            sim += ["--signing-key", str(self.signing_key)]
        if config:
            path = self.folder / "neurotrack.yaml"
            path.write_text(config)
            run += ["--config", str(path)]
        self._spawn(run, "daemon.log", env)
        if self.with_sim:
            self._spawn(sim, "sim.log", env)
        self.wait_until_serving()

    def _spawn(self, cmd: list[str], log: str, env: dict[str, str]) -> None:
        with (self.folder / log).open("wb") as out:
            self.procs.append(subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                               env=env, cwd=self.folder))

    def wait_until_serving(self, timeout_s: float = 30.0) -> None:
        """Until the daemon answers a mission download (bounded)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert all(p.poll() is None for p in self.procs), self.logs()
            if self.cli("mission", "download")[0] == 0:
                return
        raise AssertionError(f"daemon did not serve missions in {timeout_s} s\n{self.logs()}")

    def wait_for_origin(self, timeout_s: float = 20.0) -> None:
        """Until a global mission is accepted (the daemon has GPS_GLOBAL_ORIGIN)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            status, _, err = self.cli("upload", str(EXAMPLES / "square_global.csv"))
            if status == 0:
                return
            assert "GPS_GLOBAL_ORIGIN" in err, err
            time.sleep(0.2)
        raise AssertionError(f"daemon never learned the origin\n{self.logs()}")

    def cli(self, command: str, *args: str, to: str | None = None,
            process: bool = False, signed: bool = True) -> tuple[int, str, str]:
        """Run our CLI (in this process, or as ``neurotrack`` in its own); (status, out, err)."""
        argv = [*args, "--to", to or self.to]
        if signed and self.signing_key is not None:
            argv += ["--signing-key", str(self.signing_key)]
        if process:
            proc = subprocess.run([sys.executable, "-m", "neurotrack", command, *argv],
                                  capture_output=True, text=True, timeout=90, check=False)
            return proc.returncode, proc.stdout, proc.stderr
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = upload_cli.main(command, argv)
        return status, out.getvalue(), err.getvalue()

    def stored(self) -> Mission:
        mission = self.store.load()
        assert mission is not None
        return mission

    def stored_start_seq(self, expected: int, timeout_s: float = 5.0) -> int:
        """The stored start item once it is ``expected`` (or the last seen at the timeout).

        A set-current is answered at once, as ArduPilot answers it, and stored off the
        event loop right after (one write: milliseconds).
        """
        deadline = time.monotonic() + timeout_s
        seq = self.stored().start_seq
        while seq != expected and time.monotonic() < deadline:
            time.sleep(0.02)
            seq = self.stored().start_seq
        return seq

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}"
                         for p in sorted(self.folder.glob("*.log")))

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonRig]:
    daemon = DaemonRig(tmp_path_factory.mktemp("daemon"))
    try:
        daemon.start()
        daemon.wait_for_origin()
        yield daemon
    finally:
        daemon.stop()


def flat(points: Iterable[tuple[float, float]]) -> list[float]:
    return [v for p in points for v in p]


def expected_enu(path: Path) -> list[tuple[float, float]]:
    """What the daemon must drive for a file: ENU metres around the simulator's home."""
    out = []
    for it in read_waypoint_file(path):
        if it.is_home:
            continue
        if it.is_global:
            out.append(latlon_to_enu(it.x, it.y, *SIM_HOME))
        else:
            out.append((it.y, it.x))  # NED -> ENU
    return out


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.iterdir()))
def test_upload_round_trip_for_every_format_local_and_global(
    rig: DaemonRig, name: str, tmp_path: Path
) -> None:
    path = EXAMPLES / name
    # The real `neurotrack upload` process for .waypoints; main() in-process for the rest
    # (same code below the dispatcher, without a loaded machine's interpreter start-up).
    status, out, err = rig.cli("upload", str(path), process=path.suffix == ".waypoints")
    assert status == 0, err
    assert "verified by download" in out
    stored = rig.stored()
    assert flat(stored.waypoints_enu) == pytest.approx(flat(expected_enu(path)), abs=2e-4)
    for fmt in ("waypoints", "yaml"):
        copy = tmp_path / f"back.{fmt}"
        status, _, err = rig.cli("mission", "download", "-o", str(copy))
        assert status == 0, err
        back = read_waypoint_file(copy)
        assert len(back) == len(stored.items)
        assert flat((it.x, it.y) for it in back) == pytest.approx(
            flat((it.x, it.y) for it in read_waypoint_file(path)), abs=1e-7)


BAD_FILES = {
    "bad_header.waypoints": ("QGC WPL 100\n0\t0\t1\t16\t0\t0\t0\t0\t1\t1\t0\t1\n", 1),
    "field_count.waypoints": ("QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t1\t1\t0\n", 2),
    "non_numeric.csv": ("x,y\n1,2\n3,four\n", 3),
    "latitude.yaml": ("frame: global\nwaypoints:\n  - {lat: 1, lon: 2}\n  - {lat: 95, lon: 2}\n",
                      4),
    "empty.yaml": ("frame: local\nwaypoints: []\n", None),
    "far_from_home.yaml": ("frame: global\nhome: {lat: -35.36, lon: 149.16}\nwaypoints:\n"
                           "  - [-35.3601, 149.16]\n  - [-35.36, 149.71]\n", 5),
    "survey.plan": ('{"fileType": "Plan", "mission": {"version": 2, "plannedHomePosition": '
                    '[-35.36, 149.16, 584], "items": [{"type": "ComplexItem", '
                    '"complexItemType": "survey"}]}}', None),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_malformed_file_is_refused_with_its_line_before_anything_is_sent(
    tmp_path: Path, name: str
) -> None:
    text, line = BAD_FILES[name]
    path = tmp_path / name
    path.write_text(text)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", 0))
        port = listener.getsockname()[1]
        proc = subprocess.run(
            [sys.executable, "-m", "neurotrack", "upload", str(path), "--to",
             f"udpout:127.0.0.1:{port}"], capture_output=True, text=True, timeout=60, check=False)
        assert proc.returncode == 2, proc.stderr
        where = f"{path}:{line}:" if line is not None else f"{path}: "
        assert where in proc.stderr
        readable, _, _ = select.select([listener], [], [], 0.5)
        assert readable == [], "something was sent"


class LossyProxy:
    """A UDP proxy that drops datagrams in both directions with a seeded probability.

    ``cut_after`` forwards only that many datagrams from the client, then none.
    """

    def __init__(self, upstream_port: int, *, seed: int, loss: float,
                 cut_after: int | None = None) -> None:
        self.rng = random.Random(seed)
        self.loss = loss
        self.cut_after = cut_after
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.back.connect(("127.0.0.1", upstream_port))
        self.client: tuple[str, int] | None = None
        self.forwarded = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.front.getsockname()[1]}"

    def _lose(self) -> bool:
        lost = self.rng.random() < self.loss
        self.dropped += lost
        return lost

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in readable:
                with contextlib.suppress(OSError):
                    self._forward(sock)

    def _forward(self, sock: socket.socket) -> None:
        if sock is self.front:
            data, self.client = self.front.recvfrom(65535)
            cut = self.cut_after is not None and self.forwarded >= self.cut_after
            if not cut and not self._lose():
                self.forwarded += 1
                self.back.send(data)
        else:
            data = self.back.recv(65535)
            if self.client is not None and not self._lose():
                self.front.sendto(data, self.client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.front.close()
        self.back.close()


@pytest.mark.parametrize("seed", [1, 2])
def test_upload_with_a_fifth_of_datagrams_lost_completes_or_fails_cleanly(
    rig: DaemonRig, seed: int
) -> None:
    assert rig.cli("upload", str(EXAMPLES / "square_local.csv"))[0] == 0
    old = rig.stored()
    proxy = LossyProxy(rig.gcs_port, seed=seed, loss=0.2)
    try:
        status, _, err = rig.cli("upload", str(EXAMPLES / "square_local.yaml"), to=proxy.url)
    finally:
        proxy.close()
    assert proxy.dropped > 0
    time.sleep(1.6)  # any server-side timeout of an unfinished transfer has fired
    now = rig.stored()
    new_items = read_waypoint_file(EXAMPLES / "square_local.yaml")
    if status == 0:
        assert [(it.x, it.y, it.param1) for it in now.items] == [
            (it.x, it.y, it.param1) for it in new_items]
    else:
        assert status == 1, err
        assert now.items in (old.items, tuple(new_items)), "a mix of two missions"
    status, out, _ = rig.cli("mission", "download")  # memory and disk agree
    assert status == 0
    assert out.startswith(f"{len(now.items)} items")


def test_failed_upload_leaves_the_previous_mission_active_and_on_disk(rig: DaemonRig) -> None:
    assert rig.cli("upload", str(EXAMPLES / "square_local.csv"))[0] == 0
    on_disk = rig.store.path.read_bytes()
    proxy = LossyProxy(rig.gcs_port, seed=0, loss=0.0, cut_after=2)  # COUNT, item 0, silence
    try:
        # The claim is the server's: it gives up (CANCELLED) and keeps the old mission.
        # The server re-requests every 250 ms, polled at 10 Hz, six times (~2 s real);
        # with its default 5 x 250 ms the client could give up first on a loaded
        # machine, so it is given retries enough to outwait the server.
        status, _, err = rig.cli("upload", str(EXAMPLES / "square_local.yaml"), "--retries",
                                 "20", to=proxy.url)
    finally:
        proxy.close()
    assert status == 1
    assert "MAV_MISSION_OPERATION_CANCELLED" in err
    assert rig.store.path.read_bytes() == on_disk
    down = rig.folder / "after_failure.csv"
    assert rig.cli("mission", "download", "-o", str(down))[0] == 0
    assert read_waypoint_file(down) == read_waypoint_file(EXAMPLES / "square_local.csv")


def test_mission_clear_empties_the_daemon_and_its_store(rig: DaemonRig) -> None:
    assert rig.cli("upload", str(EXAMPLES / "square_local.csv"))[0] == 0
    status, out, _ = rig.cli("mission", "clear")
    assert (status, out.strip()) == (0, "mission cleared")
    assert rig.stored().is_empty
    assert rig.cli("mission", "download")[1].strip() == "mission is empty"


def test_mission_set_current_moves_the_start_and_refuses_a_missing_item(rig: DaemonRig) -> None:
    assert rig.cli("upload", str(EXAMPLES / "square_local.csv"))[0] == 0
    status, out, err = rig.cli("mission", "set-current", "2")
    assert (status, out.strip()) == (0, "mission starts at item 2"), err
    assert rig.stored_start_seq(2) == 2
    status, _, err = rig.cli("mission", "set-current", "9", "--timeout-s", "0.5")
    assert status == 1
    assert "refused" in err
    assert "stays at item 2" in err
    assert rig.stored().start_seq == 2
    assert rig.cli("upload", str(EXAMPLES / "square_global.csv"))[0] == 0
    status, out, _ = rig.cli("mission", "set-current", "0")  # home: the first waypoint
    assert (status, out.strip()) == (0, "mission starts at item 1")


def test_mission_survives_a_daemon_restart(tmp_path: Path) -> None:
    daemon = DaemonRig(tmp_path)
    try:
        daemon.start()
        assert daemon.cli("upload", str(EXAMPLES / "square_local.waypoints"))[0] == 0
        daemon.stop()
        daemon.procs.clear()
        daemon.start()
        copy = tmp_path / "after_restart.waypoints"
        assert daemon.cli("mission", "download", "-o", str(copy))[0] == 0
        assert read_waypoint_file(copy) == read_waypoint_file(
            EXAMPLES / "square_local.waypoints")
    finally:
        daemon.stop()


def test_cli_main_reports_usage_errors_with_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert upload_cli.main("upload", []) == 2
    assert upload_cli.main("mission", ["fly"]) == 2
    assert upload_cli.main("upload", ["x.yaml", "--target", "one"]) == 2
    assert "--target: want SYS/COMP, e.g. 1/191, got 'one'" in capsys.readouterr().err
    assert upload_cli.main("upload", ["x.yaml"]) == 2
    assert "x.yaml" in capsys.readouterr().err


def test_signed_daemon_takes_signed_uploads_and_ignores_unsigned_clients(tmp_path: Path) -> None:
    key = tmp_path / "signing.key"
    key.write_text(os.urandom(32).hex() + "\n")
    daemon = DaemonRig(tmp_path, signing_key=key)
    try:
        daemon.start()
        status, out, err = daemon.cli("upload", str(EXAMPLES / "square_local.yaml"))
        assert status == 0, err
        assert "verified by download" in out
        status, _, err = daemon.cli("mission", "clear", "--timeout-s", "0.3", "--retries", "1",
                                    signed=False)
        assert status == 1
        assert "no answer from 1/191" in err
        assert not daemon.stored().is_empty  # the unsigned clear was never acted on
    finally:
        daemon.stop()
