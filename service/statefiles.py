"""Files in the state directory: written atomically, and off the event loop.

:func:`write_atomic` writes a temporary file next to the target, fsyncs it,
renames it over the target and fsyncs the folder, so after a crash or power loss
the file holds the old content or the new, never a mix.

:class:`LatestWriter` runs such writes in one worker thread so that an fsync
(milliseconds on an SD card, tens of them when the card is busy) never delays a
control tick, and coalesces them: while one write is in flight, further requests
only replace the one waiting behind it, so a burst of 100 mission commands costs
two or three writes, not 100. Every request gets a future that completes when a
write of it, or of a newer request that superseded it, is on disk.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Generic, TypeVar

T = TypeVar("T")


def write_atomic(path: Path, data: bytes,
                 before_rename: Callable[[Path], None] | None = None) -> None:
    """Replace ``path`` with ``data`` atomically (temp file, fsync, rename, fsync folder).

    Args:
        path: the file.
        data: its new content.
        before_rename: a fault-injection hook for tests, called with the written
            temporary file before it is renamed.

    Raises:
        OSError: the file could not be written; the old one is intact.
    """
    tmp = path.with_name(path.name + ".tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)
    if before_rename is not None:
        before_rename(tmp)
    os.replace(tmp, path)
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


class LatestWriter(Generic[T]):
    """Runs ``write(item)`` off the caller's thread, one at a time, the newest request first.

    Args:
        write: writes one item (raises on failure; the future carries the error).
        executor: where writes run (a one-thread pool in the daemon); None writes
            inline, in the caller's thread (tests, tools).
    """

    def __init__(self, write: Callable[[T], None], executor: Executor | None = None) -> None:
        self._write = write
        self._executor = executor
        self._lock = threading.Lock()
        self._pending: tuple[T, list[Future[None]]] | None = None
        self._running = False
        self.requests = 0
        self.writes = 0

    def submit(self, item: T) -> Future[None]:
        """Ask for ``item`` to be written; the future completes once it (or a newer
        request that superseded it) is written, with the write's exception if it failed."""
        future: Future[None] = Future()
        with self._lock:
            self.requests += 1
            waiting = [] if self._pending is None else self._pending[1]
            self._pending = (item, [*waiting, future])
            start = not self._running
            self._running = True
        if start:
            if self._executor is None:
                self._drain()
            else:
                self._executor.submit(self._drain)
        return future

    @property
    def idle(self) -> bool:
        """Nothing in flight and nothing waiting."""
        with self._lock:
            return not self._running

    def _drain(self) -> None:
        while True:
            with self._lock:
                if self._pending is None:
                    self._running = False
                    return
                item, futures = self._pending
                self._pending = None
            error: BaseException | None = None
            try:
                self._write(item)
            except Exception as exc:  # handed to every waiter; the writer goes on
                error = exc
            self.writes += 1
            for future in futures:
                if error is None:
                    future.set_result(None)
                else:
                    future.set_exception(error)
