"""The daemon's CPU-heavy path work (upload checks, path builds) in one worker process.

Why a process. A path build for a 2000-item mission takes ~0.2 s of CPU. In a worker
thread it held the GIL in turns with the event loop, and every system call the loop
made in a tick (sending the setpoint, telemetry, the run log) gave the GIL away and
waited up to a switch interval to get it back: 2 and 6 missed ticks (gaps of 57 and
93 ms at 50 Hz) while a 2000-item mission was uploaded and built, at load 1
(docs/RELIABILITY.md, "Path budget"). A process has its own GIL; only what crosses
the boundary costs the daemon anything: the request pickled, the answer unpickled
(a path as arrays only, :mod:`neurotrack.path_transfer`).

::

    PathWorker.submit(fn, *args) ──> one worker process ("spawn")
        │ its start: a fresh interpreter, imports, RLIMIT_AS set (in the background)
        ├─ fn raises: the same exception (made picklable if it is not)
        ├─ the worker dies (OOM kill, a signal): BrokenProcessPool for its futures;
        │  the next submit starts a new worker
        └─ no process can be started (a sandbox without sem_open, fork refused):
           a warning, and the work runs in one thread from then on

Start method: ``spawn``. ``fork`` from the daemon, which has threads (store writes,
log compression, the pool's own), can copy a lock held by another thread and hang
the child; ``forkserver`` adds a server process and a socket to keep alive. A spawned
worker is a fresh interpreter (fork + exec: system calls in the unit's
``@system-service`` filter). Its one cost, importing numpy and the path code, is paid
once at start-up, in the background, and again only after a worker died.

Memory: the worker's address space is capped (``RLIMIT_AS``, set by ``prlimit64``,
which the unit's filter allows) at what it has after its imports plus
:data:`WORKER_HEADROOM_B`, so a build that would run away fails with MemoryError in
the worker (reported like an undrivable path) and never takes the daemon's memory.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import pickle
import resource
import signal
import threading
from collections.abc import Callable
from concurrent.futures import (
    BrokenExecutor,
    Executor,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
)
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = ["WORKER_HEADROOM_B", "PathWorker", "WorkerInfo"]

_log = logging.getLogger(__name__)
T = TypeVar("T")

#: Address space a worker may add after its imports [B]. The largest path within the
#: budget (150 000 samples) peaks near 110 MB (docs/RELIABILITY.md, "Path budget"): 4x
#: that leaves room for a slow machine's allocator and stays far below a rover
#: computer's memory.
WORKER_HEADROOM_B = 512 << 20
#: What the worker imports before its memory is capped (their code and numpy's
#: thread buffers count in the base, not against the headroom).
_PRELOAD = ("numpy", "neurotrack.waypoints", "neurotrack.service.control.reference",
            "neurotrack.service.mission.pathcheck", "neurotrack.service.mission.follower")
_START_METHOD = "spawn"
TERMINATE_WAIT_S = 2.0  # real seconds a terminated worker is given to end, at shutdown
_SUBMIT_ATTEMPTS = 2  # a worker found dead at submit is replaced once, then reported

_WORKER = {"memory_limit": "not set"}  # (in the worker) what _init_worker did


@dataclass(frozen=True, slots=True)
class WorkerInfo:
    """What a worker process reports of itself.

    Attributes:
        pid: its process id.
        memory_limit: its address-space cap in words ("1.2 GB" or why there is none).
    """

    pid: int
    memory_limit: str


def _vm_size_b() -> int:
    """This process's address space [B] (Linux: /proc/self/status VmSize)."""
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise ValueError("no VmSize in /proc/self/status")


def _init_worker(headroom_b: int | None) -> None:
    """(In the worker) import the path code, then cap the address space."""
    # SIGINT goes to the whole process group on Ctrl-C: the daemon decides when the
    # worker ends (shutdown), not the terminal.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = multiprocessing.parent_process()
    if parent is not None and parent.sentinel is not None:
        threading.Thread(target=_exit_with, args=(parent.sentinel,), name="parent-watch",
                         daemon=True).start()
    for name in _PRELOAD:
        importlib.import_module(name)
    if headroom_b is None:
        _WORKER["memory_limit"] = "none asked"
        return
    try:
        limit_b = _vm_size_b() + headroom_b
        _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard != resource.RLIM_INFINITY:
            limit_b = min(limit_b, hard)
        resource.setrlimit(resource.RLIMIT_AS, (limit_b, hard))
    except (OSError, ValueError) as exc:  # never a reason for the worker not to run
        _WORKER["memory_limit"] = f"none: {type(exc).__name__}: {exc}"
    else:
        _WORKER["memory_limit"] = f"{limit_b / 1e9:.2f} GB"


def _exit_with(sentinel: int) -> None:
    """(In the worker) end this process once the daemon's has ended (``sentinel`` is
    readable then). Without it a daemon killed with SIGKILL left its worker waiting
    for work forever (the pool's queue is open in the worker too, so it sees no EOF);
    under systemd the unit's cgroup is killed anyway, elsewhere nothing else would."""
    multiprocessing.connection.wait([sentinel])
    os._exit(0)


def _info() -> WorkerInfo:
    return WorkerInfo(os.getpid(), _WORKER["memory_limit"])


def _portable(exc: Exception) -> Exception:
    """``exc`` if it survives pickling, else one of its builtin base classes with its
    message: an exception the daemon cannot unpickle would break the pool."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # (anything pickling raises: TypeError, PicklingError, ...)
        for base in (ValueError, MemoryError):  # the daemon tells these apart
            if isinstance(exc, base):
                return base(str(exc))
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


def _call(fn: Callable[..., T], args: tuple[Any, ...]) -> T:
    """(In the worker) run one job."""
    try:
        return fn(*args)
    except Exception as exc:
        portable = _portable(exc)
        if portable is exc:
            raise
        raise portable from exc


class PathWorker(Executor):
    """One worker process for the path work, restarted when it dies (module docstring).

    An ``Executor``: ``loop.run_in_executor(worker, fn, *args)`` and
    ``worker.submit(fn, *args)`` run ``fn`` (picklable, as its arguments and result)
    in the worker. ``submit`` never raises but after :meth:`shutdown`: a failure is
    the future's exception.

    Args:
        headroom_b: address space the worker may add after its imports [B]; None:
            no cap.
        processes: False: run the work in a thread (as when no process can start).
    """

    def __init__(self, headroom_b: int | None = WORKER_HEADROOM_B, *,
                 processes: bool = True) -> None:
        self._headroom_b = headroom_b
        self._lock = threading.Lock()  # _pool is replaced from the pool's own thread
        self._pool: Executor | None = None
        self._threads: ThreadPoolExecutor | None = None
        self._processes = processes
        self._closed = False
        self.info: WorkerInfo | None = None  # the live worker's, once it reported
        self.starts = 0  # worker pools started (1 + restarts after a death)

    @property
    def in_process(self) -> bool:
        """The work runs in a worker process (False: in the fallback thread)."""
        return self._processes

    def start(self) -> None:
        """Start the worker now, in the background (returns at once); it logs its pid
        and memory cap when it is up (a worker started later, after one died, too)."""
        self._current()

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        """Run ``fn(*args)`` in the worker (keyword arguments are not taken)."""
        if kwargs:
            raise TypeError("PathWorker.submit takes positional arguments only")
        if self._closed:
            raise RuntimeError("cannot schedule new futures after shutdown")
        error: Exception | None = None
        for _ in range(_SUBMIT_ATTEMPTS):
            pool = self._current()
            try:
                future: Future[T] = pool.submit(_call, fn, args)
            except BrokenExecutor as exc:  # it died while idle: a new one, once
                error = exc
                self._drop(pool)
                continue
            except (OSError, NotImplementedError, ImportError) as exc:
                error = exc
                self._fall_back(pool, exc)
                continue
            future.add_done_callback(functools.partial(self._finished, pool))
            return future
        failed: Future[T] = Future()
        failed.set_exception(error if error is not None else BrokenProcessPool("no worker"))
        return failed

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Drop queued work (``cancel_futures``) and end the worker: a running job is
        not waited for, the process is terminated."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
            threads = self._threads
            info = self.info
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=cancel_futures)
            if info is not None:
                _terminate(info.pid, wait)
        if threads is not None and threads is not pool:
            threads.shutdown(wait=wait, cancel_futures=cancel_futures)

    # ----------------------------------------------------------------- internals

    def _current(self) -> Executor:
        with self._lock:
            pool, fresh = self._pool, self._pool is None
            if pool is None:
                pool = self._pool = self._make()
        if fresh:  # (outside the lock: a done future runs its callback at once)
            with contextlib.suppress(BrokenExecutor, OSError, NotImplementedError, ImportError):
                info = pool.submit(_call, _info, ())
                info.add_done_callback(functools.partial(self._started, pool))
        return pool

    def _make(self) -> Executor:
        """(Under the lock) a new pool: a process if it can be had, else the thread."""
        if self._processes:
            try:
                pool: Executor = ProcessPoolExecutor(
                    max_workers=1, mp_context=multiprocessing.get_context(_START_METHOD),
                    initializer=_init_worker, initargs=(self._headroom_b,))
            except (OSError, NotImplementedError, ImportError) as exc:
                self._processes = False
                _log.warning("event=path_worker_unavailable error=%r fallback=thread", str(exc))
            else:
                self.starts += 1
                return pool
        if self._threads is None:
            self._threads = ThreadPoolExecutor(max_workers=1, thread_name_prefix="path-work")
        return self._threads

    def _fall_back(self, pool: Executor, exc: BaseException | None) -> None:
        """No process could be started for ``pool``: the thread from now on."""
        with self._lock:
            if self._pool is pool:
                self._pool = None
            self._processes = False
        pool.shutdown(wait=False, cancel_futures=True)
        _log.warning("event=path_worker_unavailable error=%r fallback=thread", str(exc))

    def _drop(self, pool: Executor) -> None:
        """``pool``'s worker died: the next submit starts another (the broken pool
        has already terminated and joined what it had)."""
        with self._lock:
            if self._pool is not pool:
                return
            self._pool = None
            self.info = None

    def _finished(self, pool: Executor, future: Future[Any]) -> None:
        """(In the pool's thread) a job ended; a dead worker is replaced at the next submit."""
        if not future.cancelled() and isinstance(future.exception(), BrokenExecutor):
            if not self._closed:  # (a shutdown ends it on purpose)
                _log.error("event=path_worker_died error=%r", str(future.exception()))
            self._drop(pool)

    def _started(self, pool: Executor, future: Future[WorkerInfo]) -> None:
        """(In the pool's thread) the worker is up, or died starting."""
        if future.cancelled():
            return
        if future.exception() is not None:  # it died before it was up: it never will be
            self._fall_back(pool, future.exception())
            return
        info = future.result()
        with self._lock:
            if self._pool is pool:
                self.info = info
        _log.info("event=path_worker_started pid=%d memory_limit=%r in_process=%s", info.pid,
                  info.memory_limit, self._processes)


def _terminate(pid: int, wait: bool) -> None:
    """End our worker ``pid`` (only if it is still our child: a pid may be reused);
    ``wait``: until it has ended (SIGKILL after TERMINATE_WAIT_S)."""
    for child in multiprocessing.active_children():
        if child.pid == pid:
            with contextlib.suppress(OSError):
                child.terminate()
                if wait:
                    child.join(TERMINATE_WAIT_S)
                    if child.is_alive():
                        child.kill()
                        child.join(TERMINATE_WAIT_S)
