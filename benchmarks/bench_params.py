"""Cost of the parameter protocol on the event loop, per message (medians of batches).

Rows: a PARAM_REQUEST_LIST answered (every PARAM_VALUE packed), a PARAM_SET refused
(the value checked as a whole configuration is), a PARAM_SET accepted (checked, the
control loop retuned; the file is written in a worker thread by the daemon, so not
here). The flood limits of ``service/mavlink/params.py`` are set from these: at
SET_RATE_HZ accepted sets a second the loop spends the accepted cost times that.

    python benchmarks/bench_params.py [--batch 200] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from typing import Any

from neurotrack.service.config import load_config
from neurotrack.service.daemon import build_control
from neurotrack.service.live_params import LiveParameters
from neurotrack.service.mavlink.params import ParamServer
from pymavlink.dialects.v20 import ardupilotmega as mavlink2


class _Link:
    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, 1, 191)

    def send(self, msg: Any) -> None:
        msg.pack(self.mav)


def _from_gcs(msg: Any) -> Any:
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(mavlink2.MAVLink(None, 255, 190)))[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as state:
        live = LiveParameters(load_config(None, {"storage.state_dir": state}))
        live.attach(build_control(live.config))
        live._write = lambda values: None  # type: ignore[method-assign]  # the thread's part
        link = _Link()
        server = ParamServer(live.table, value=live.value, set=live.set, links=[link],
                             send_text=lambda *a: None, clock=lambda: 0.0)
        server._sets.take = lambda: True  # type: ignore[method-assign]  # limits off
        server._listed.clear()
        rows = {
            "PARAM_REQUEST_LIST": [_from_gcs(mavlink2.MAVLink_param_request_list_message(1, 191))],
            "PARAM_SET refused": [_from_gcs(mavlink2.MAVLink_param_set_message(
                1, 191, b"LIM_SPEED", 25.0, 9))],
            "PARAM_SET accepted": [_from_gcs(mavlink2.MAVLink_param_set_message(
                1, 191, b"LIM_SPEED", v, 9)) for v in (0.9, 0.95)],
        }
        print(f"{'message':24s} {'us per message':>16s}")
        for name, msgs in rows.items():
            times = []
            for _ in range(args.repeats):
                began = time.perf_counter()
                for i in range(args.batch):
                    server._listed.clear()
                    server.handle(msgs[i % len(msgs)], link)
                times.append((time.perf_counter() - began) / args.batch)
            print(f"{name:24s} {statistics.median(times) * 1e6:16.0f}")


if __name__ == "__main__":
    main()
