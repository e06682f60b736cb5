"""Cost of a mission transfer, against bare pymavlink measured in the same run.

Rows (medians over ``--repeats`` runs, per mission size):

* ``upload N``: ``UploadTransfer`` against the real ``MissionServer`` over an
  in-memory link (every message packed and parsed, as on a wire; no sockets, no
  waiting): COUNT, N requests, N items, ACK, then validation, conversion to ENU and
  the atomic store write (temporary file, fsync, rename, fsync of the directory).
* ``download N``: ``DownloadTransfer`` of the same mission.
* ``file read N``: ``read_waypoint_file`` of the mission as QGC WPL (parse + validate).

Baseline for each transfer row: pymavlink packing and parsing the same 2N + 2
messages, the irreducible encode/decode cost of the exchange. The ratio says how much
the state machines, validation and (for uploads) the fsynced store add.

    python benchmarks/bench_missions.py [--sizes 10,100,1000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from neurotrack.service.mission.client import DownloadTransfer, MissionTransfer, UploadTransfer
from neurotrack.service.mission.files import format_items, read_waypoint_file
from neurotrack.service.mission.model import MissionItem
from neurotrack.service.mission.server import MissionServer
from neurotrack.service.mission.store import MissionStore
from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def _items(n: int) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(i, 1, 16, 0.5 * i, 0.25 * i) for i in range(n))


class _Pipe:
    """Client <-> server in one thread: each message packed, parsed and handled at once."""

    def __init__(self, folder: Path) -> None:
        self.client_mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.server_mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
        self.server = MissionServer(store=MissionStore(folder / "mission.json"),
                                    origin=lambda: None, on_mission=lambda _m: None,
                                    clock=time.monotonic)
        self.transfer: MissionTransfer | None = None
        self.inbox: list[Any] = []

    def send(self, msg: Any) -> None:  # the server's ReplyLink
        self.inbox.append(self.client_mav.decode(bytearray(msg.pack(self.server_mav))))

    def client_send(self, msg: Any) -> None:
        self.server.handle(self.server_mav.decode(bytearray(msg.pack(self.client_mav))), self)

    def run(self, transfer: MissionTransfer) -> None:
        self.transfer = transfer
        transfer.start()
        while transfer.outcome is None:
            if not self.inbox:
                raise RuntimeError("transfer stalled")
            transfer.handle(self.inbox.pop(0))
        if not transfer.outcome.ok:
            raise RuntimeError(transfer.outcome.reason)


def _baseline(n: int) -> Callable[[], None]:
    """Pack and parse the messages of an n-item exchange with bare pymavlink."""
    tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    items = _items(n)

    def run() -> None:
        rx.decode(bytearray(mavlink2.MAVLink_mission_count_message(1, 191, n, 0).pack(tx)))
        for it in items:
            req = mavlink2.MAVLink_mission_request_int_message(255, 190, it.seq, 0)
            tx.decode(bytearray(req.pack(rx)))
            rx.decode(bytearray(it.to_message(1, 191, local_scale=1e4).pack(tx)))
        tx.decode(bytearray(mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0).pack(rx)))
    return run


def _median_s(fn: Callable[[], None], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _rows(n: int, repeats: int, folder: Path) -> list[tuple[str, float, float | None]]:
    pipe = _Pipe(folder)
    items = _items(n)
    kw: dict[str, Any] = {"send": pipe.client_send, "clock": time.monotonic}
    upload = _median_s(lambda: pipe.run(UploadTransfer(items, **kw)), repeats)
    download = _median_s(lambda: pipe.run(DownloadTransfer(**kw)), repeats)
    base = _median_s(_baseline(n), repeats)
    path = folder / "m.waypoints"
    path.write_text(format_items(items, "wpl")[0])
    read = _median_s(lambda: read_waypoint_file(path) and None, repeats)
    return [(f"upload {n}", upload, base), (f"download {n}", download, base),
            (f"file read {n}", read, None)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10,100,1000")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"{'case':<16} {'median ms':>10} {'per item us':>12} {'baseline ms':>12} {'ratio':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(s) for s in args.sizes.split(",")):
            for name, t, base in _rows(n, args.repeats, Path(tmp)):
                b = f"{base * 1e3:12.3f} {t / base:7.1f}" if base else f"{'-':>12} {'-':>7}"
                print(f"{name:<16} {t * 1e3:10.3f} {t / n * 1e6:12.1f} {b}")


if __name__ == "__main__":
    main()
