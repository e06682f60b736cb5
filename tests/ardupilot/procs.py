"""The processes of an ArduPilot-tier run: ArduPilot's Rover SITL and the real daemon.

* :func:`find_ardupilot` finds ArduPilot's ``ardurover`` SITL binary and its default
  parameter files: ``$ARDUPILOT_SITL`` (the folder, or the binary in it), else
  ``../shared/ardupilot/`` next to the repository (or next to the main checkout,
  from a git worktree).
* :class:`ArduRover` runs one SITL in its own folder on free ports:
  ``-S -w --speedup N --model rover|rover-skid --defaults ...``. It waits for a
  connection on SERIAL0 before its clock starts; SERIAL1 and SERIAL2 are further
  MAVLink ports (TCP base, base + 2, base + 3).
* :class:`DaemonProcess` runs the real ``neurotrack run`` with the stock
  ``deploy/neurotrack.yaml``, of which only the link URLs are changed (checked when
  the copy is written; the state folder is ``--state-dir``, as the systemd unit
  gives it), and uploads with ``neurotrack upload``.

Every process is started in its own session and killed with its group in
``close()``; on Linux the children also get SIGKILL if the test process dies, so
no process outlives a test.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
STOCK_CONFIG = ROOT / "deploy" / "neurotrack.yaml"
SITL_ENV = "ARDUPILOT_SITL"
MODELS = ("rover", "rover-skid")
# CMAC, ArduPilot SITL's usual home (and our simulator's default), facing north
HOME = (-35.363262, 149.165237, 584.0, 0.0)
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class ArduPilotDist:
    """Where ArduPilot's SITL binary and its default parameter files are."""

    directory: Path

    @property
    def binary(self) -> Path:
        return self.directory / "ardurover"

    def defaults(self, model: str) -> str:
        """The ``--defaults`` value of a model: skid needs both files."""
        files = [self.directory / "rover.parm"]
        if model == "rover-skid":
            files.append(self.directory / "rover-skid.parm")
        return ",".join(str(f) for f in files)


def _repository_roots() -> list[Path]:
    """This checkout, and the main checkout when this one is a git worktree."""
    roots = [ROOT]
    git = ROOT / ".git"
    if git.is_file():  # a worktree: "gitdir: <main>/.git/worktrees/<name>"
        text = git.read_text().strip()
        if text.startswith("gitdir:"):
            gitdir = Path(text.removeprefix("gitdir:").strip())
            common = gitdir / "commondir"
            main_git = (gitdir / common.read_text().strip()).resolve() if common.exists() \
                else gitdir.parent.parent
            roots.append(main_git.parent)
    return roots


def find_ardupilot() -> ArduPilotDist | str:
    """The SITL distribution, or a one-line reason why there is none.

    ``$ARDUPILOT_SITL`` (the folder or the binary) if set, else
    ``../shared/ardupilot`` next to the repository (next to the main checkout
    too, when this is a git worktree).
    """
    env = os.environ.get(SITL_ENV)
    if env:
        where = Path(env)
        dist = ArduPilotDist(where.parent if where.is_file() else where)
        if os.access(dist.binary, os.X_OK):
            return dist
        return f"no ArduPilot SITL: ${SITL_ENV}={env} has no executable {dist.binary.name}"
    tried = [ArduPilotDist(root.parent / "shared" / "ardupilot") for root in _repository_roots()]
    for dist in tried:
        if os.access(dist.binary, os.X_OK):
            return dist
    return (f"no ArduPilot SITL: set ${SITL_ENV}, or put ardurover in "
            f"{tried[0].directory}")


def _die_with_parent() -> Callable[[], None] | None:
    if not sys.platform.startswith("linux"):
        return None
    libc = ctypes.CDLL(None, use_errno=True)

    def hook() -> None:
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)

    return hook


def spawn(argv: Sequence[str], *, cwd: Path, log: Path,
          env: Mapping[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Start a child in its own session (killable as a group), output to ``log``."""
    with log.open("ab") as out:
        return subprocess.Popen(list(argv), cwd=cwd, stdout=out, stderr=subprocess.STDOUT,
                                env=dict(env) if env is not None else None,
                                start_new_session=True,
                                preexec_fn=_die_with_parent())  # noqa: PLW1509 - before threads


def kill_group(proc: subprocess.Popen[bytes] | None, *, term_s: float = 5.0) -> None:
    """SIGTERM the child's process group (SIGCONT first: it may be stopped), then
    SIGKILL after ``term_s``; always reaped."""
    if proc is None:
        return
    for sig in (signal.SIGCONT, signal.SIGTERM):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=term_s)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)  # whatever of the group is left
    proc.wait()


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A loopback port nothing is bound to right now."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("0.0.0.0", port))
        except OSError:
            return False
        return True


def free_serial_base() -> int:
    """A TCP port P with P, P + 2 and P + 3 free (SERIAL0, 1, 2 of one SITL)."""
    for _ in range(200):
        base = free_port()
        if base + 3 < 65536 and all(_port_free(base + k, socket.SOCK_STREAM) for k in (0, 2, 3)):
            return base
    raise RuntimeError("no free block of TCP ports for a SITL")


@dataclass
class ArduRover:
    """One ArduPilot Rover SITL process in ``workdir``."""

    dist: ArduPilotDist
    workdir: Path
    model: str = "rover"
    speedup: float = 10.0
    home: tuple[float, float, float, float] = HOME
    base_port: int = 0
    rc_in_port: int = 0
    proc: subprocess.Popen[bytes] | None = None

    @property
    def log(self) -> Path:
        return self.workdir / "ardurover.log"

    def serial_port(self, n: int) -> int:
        """TCP port of SERIALn (0, 1 or 2)."""
        return self.base_port + {0: 0, 1: 2, 2: 3}[n]

    def url(self, n: int) -> str:
        return f"tcp:127.0.0.1:{self.serial_port(n)}"

    def start(self) -> None:
        """Start the SITL; it listens on SERIAL0 and waits for a connection there."""
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.base_port = free_serial_base()
        self.rc_in_port = free_port(socket.SOCK_DGRAM)
        home = ",".join(f"{v:.8f}".rstrip("0").rstrip(".") for v in self.home)
        argv = [str(self.dist.binary), "-S", "-w", "--model", self.model,
                "--speedup", f"{self.speedup:g}", "--defaults", self.dist.defaults(self.model),
                "--base-port", str(self.base_port), "--rc-in-port", str(self.rc_in_port),
                "-I0", "--home", home]
        self.proc = spawn(argv, cwd=self.workdir, log=self.log)
        deadline = time.monotonic() + 20.0
        marker = f"SERIAL0 on TCP port {self.serial_port(0)}"
        while marker not in self.log_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"ardurover did not start:\n{self.log_text()[-2000:]}")
            time.sleep(0.02)

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def close(self) -> None:
        kill_group(self.proc, term_s=2.0)


class _Drop:
    def __repr__(self) -> str:
        return "DROP"


DROP = _Drop()  # an edit's value that removes the key (another tracker's gains)


def stock_config_with(edits: Mapping[str, object]) -> str:
    """deploy/neurotrack.yaml with ``edits`` (dotted keys) applied line by line.

    Each edited key's line is rewritten in place (its comment kept), or removed if
    its value is :data:`DROP`; the result is checked to differ from the stock file
    in exactly the edited keys.
    """
    text = STOCK_CONFIG.read_text()
    lines = text.splitlines(keepends=True)
    section = None
    done: set[str] = set()
    for i, line in enumerate(lines):
        top = re.match(r"^([a-z_]+):\s*(#.*)?$", line)
        if top:
            section = top.group(1)
            continue
        m = re.match(r"^(\s+)([a-z_0-9]+):(\s*)([^#\n]*?)(\s*#.*)?\n?$", line)
        if m and section is not None and f"{section}.{m.group(2)}" in edits:
            key = f"{section}.{m.group(2)}"
            done.add(key)
            if edits[key] is DROP:
                lines[i] = ""
                continue
            value = yaml.safe_dump(edits[key], default_flow_style=True).strip()
            value = value.removesuffix("\n...").strip()
            comment = m.group(5) or ""
            lines[i] = f"{m.group(1)}{m.group(2)}: {value}{comment}\n"
            done.add(key)
    missing = set(edits) - done
    if missing:
        raise KeyError(f"not in {STOCK_CONFIG.name}: {sorted(missing)}")
    out = "".join(lines)
    stock = yaml.safe_load(text)
    edited = yaml.safe_load(out)
    for key, value in edits.items():
        sec, name = key.split(".")
        if value is DROP:
            del stock[sec][name]
        else:
            stock[sec][name] = value
    if stock != edited:
        raise AssertionError("the edited config differs from the stock one beyond the edits")
    return out


@dataclass
class DaemonProcess:
    """The real ``neurotrack run`` against the SITL, with the stock config.

    ``edits`` beyond the link URLs are for the benchmark
    only (``link.stream_rate_hz`` for the issue's baseline, the cruise speed);
    the tier's tests use the stock file.
    """

    workdir: Path
    link_url: str
    speedup: float
    auto_engage: bool = False
    edits: Mapping[str, object] = field(default_factory=dict)
    gcs_port: int = field(default_factory=lambda: free_port(socket.SOCK_DGRAM))
    proc: subprocess.Popen[bytes] | None = None

    @property
    def state_dir(self) -> Path:
        return self.workdir / "state"

    @property
    def log(self) -> Path:
        return self.workdir / "daemon.log"

    @property
    def config_path(self) -> Path:
        return self.workdir / "neurotrack.yaml"

    @property
    def gcs_url(self) -> str:
        return f"udpout:127.0.0.1:{self.gcs_port}"

    def write_config(self) -> Path:
        edits = {"link.url": self.link_url, "link.gcs_url": f"udpin:127.0.0.1:{self.gcs_port}",
                 **self.edits}
        self.config_path.write_text(stock_config_with(edits))
        return self.config_path

    def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-m", "neurotrack", "run", "--config", str(self.write_config()),
                "--state-dir", str(self.state_dir), "--speedup", f"{self.speedup:g}"]
        if self.auto_engage:
            argv.append("--auto-engage")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("NOTIFY_SOCKET", None)
        self.proc = spawn(argv, cwd=ROOT, log=self.log, env=env)

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_log(self, pattern: str, what: str, timeout_s: float = 30.0) -> None:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while not rx.search(self.log_text()):
            if not self.alive():
                raise AssertionError(f"{what}: the daemon exited\n{self.log_text()[-3000:]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {timeout_s} s\n"
                                     f"{self.log_text()[-3000:]}")
            time.sleep(0.05)

    def upload(self, mission: Path, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
        """``neurotrack upload`` to the daemon's GCS link, as an operator would."""
        return subprocess.run([sys.executable, "-m", "neurotrack", "upload", str(mission),
                               "--to", self.gcs_url], cwd=ROOT, capture_output=True, text=True,
                              timeout=timeout_s, check=False)

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    def close(self) -> None:
        kill_group(self.proc)
