"""Why the corners of the square miss their waypoints and counter-steer (issue 13 item 3).

Flies the 20 m square at 0.8 m/s on ArduPilot's real Rover SITL with the daemon
(stock config, ``link.stream_rate_hz: 40``) once per variant, each a list of
``KEY=VALUE`` config edits, and prints per variant and model:

* from ArduPilot's own reports (``tests/ardupilot/judge.py``): the worst waypoint
  miss, yaw-rate sign changes (over 0.1 rad/s), the largest true yaw rate against
  the turn (the counter-steer) and cross-track RMS;
* from the daemon's run log, over the three corners: the largest |yaw rate| the path
  asked for (ref_w, on the arcs), and on those arcs (the ticks within 5 % of it) the
  mean |yaw rate| the daemon commanded (w_cmd) and the mean the rover achieved (its
  heading's rate over 0.1 s); and the largest lateral error at the points closest to
  the waypoints (negative: outside the turn).

``commanded / asked`` well above 1 with ``achieved`` flat means the vehicle could not
turn as tightly as the path (its turning radius); a lateral error at the apex with
``achieved`` close to ``asked`` means the tracker needed that error to command the
turn it got (its gains).

    python benchmarks/bench_corners.py [--models rover,rover-skid] [--speedup 5]
        [--variant "path.turn_radius_m=0.7 path.swerve_yaw_rate_rad_s=0 controller.k2=5"]...

Without ``--variant``: the stock config and the pre-issue-13 corners (0.7 m rounded
inside, k2 = 5). Needs ArduPilot's SITL; without it, says so and exits 0.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.ardupilot.flights import Flight, fly_daemon  # noqa: E402 - after the path set-up
from tests.ardupilot.missions import SQUARE  # noqa: E402
from tests.ardupilot.procs import find_ardupilot  # noqa: E402

CRUISE_MPS = 0.8
DEFAULT_VARIANTS = (
    "",
    "path.turn_radius_m=0.7 path.swerve_yaw_rate_rad_s=0 path.skid_turn_radius_m=null "
    "controller.k2=5",
)


def _edits(variant: str) -> dict[str, object]:
    edits: dict[str, object] = {"link.stream_rate_hz": 40.0}
    for item in variant.split():
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"a variant is KEY=VALUE items, got {item!r}")
        edits[key] = yaml.safe_load(value)
    return edits


def _run_log(flight: Flight) -> list[dict[str, str]]:
    assert flight.daemon_state_dir is not None
    runs = sorted((flight.daemon_state_dir / "runs").glob("run-*.csv"))
    with runs[-1].open(newline="") as f:
        return [r for r in csv.DictReader(f)
                if r["state"] in ("tracking", "stopping") and r["pose_x"] and r["ref_w"]]


def corner_view(rows: list[dict[str, str]]) -> dict[str, float]:
    """Asked / commanded / achieved yaw rates and the apex lateral errors (run log)."""
    t = [float(r["t"]) for r in rows]
    th = [float(r["pose_theta"]) for r in rows]
    achieved = []
    j = 0
    for i in range(len(rows)):
        j = max(j, i)
        while j < len(rows) - 1 and t[j] - t[i] < 0.1:
            j += 1
        d = math.atan2(math.sin(th[j] - th[i]), math.cos(th[j] - th[i]))
        achieved.append(d / (t[j] - t[i]) if t[j] > t[i] else 0.0)
    apex = []
    for wx, wy in SQUARE.waypoints_enu[:-1]:  # the three corners (the last is the stop)
        k = min(range(len(rows)), key=lambda i: math.hypot(float(rows[i]["pose_x"]) - wx,
                                                           float(rows[i]["pose_y"]) - wy))
        apex.append(float(rows[k]["e_l"]))
    # On the arcs: the ticks where the path asks for (nearly) its largest yaw rate.
    asked = [abs(float(r["ref_w"])) for r in rows]
    top = max(asked)
    arc = [i for i, a in enumerate(asked) if a >= 0.95 * top]
    return {
        "asked": top,
        "commanded": sum(abs(float(rows[i]["w_cmd"])) for i in arc) / len(arc),
        "achieved": sum(abs(achieved[i]) for i in arc) / len(arc),
        "apex_e_l": max(apex, key=abs),
    }


def counter_steer(flight: Flight) -> float:
    """The largest true yaw rate against the square's (clockwise) turns [rad/s]."""
    assert flight.engage_s is not None
    rates = [r.value for r in flight.observer.yaw_rates(flight.boot) if r.t_s >= flight.engage_s]
    return max(0.0, -min(rates, default=0.0))  # SIMSTATE zgyro: clockwise positive


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", default="rover,rover-skid")
    parser.add_argument("--speedup", type=float, default=5.0)
    parser.add_argument("--variant", action="append", help="config edits, space-separated")
    args = parser.parse_args(argv)
    dist = find_ardupilot()
    if isinstance(dist, str):
        print(f"bench_corners skipped: {dist}")
        return 0
    variants = args.variant or list(DEFAULT_VARIANTS)
    header = ("variant", "model", "miss [m]", "reversals", "counter-steer [rad/s]",
              "xt RMS [m]", "asked |w|", "commanded |w|", "achieved |w|", "apex e_L [m]")
    lines = ["| " + " | ".join(header) + " |", "|---|---|" + "---:|" * (len(header) - 2)]
    with tempfile.TemporaryDirectory(prefix="bench-corners-") as scratch:
        for n, variant in enumerate(variants):
            for model in args.models.split(","):
                flight = fly_daemon(dist, Path(scratch) / f"{n}-{model}", model=model,
                                    speedup=args.speedup, mission=SQUARE, cruise_mps=CRUISE_MPS,
                                    edits=_edits(variant))
                m = flight.metrics()
                if m is None or not flight.finished:
                    lines.append(f"| {variant or 'stock'} | {model} | did not finish |")
                    continue
                view = corner_view(_run_log(flight))
                lines.append(
                    f"| {variant or 'stock'} | {model} | {m.worst_waypoint_miss_m:.2f} | "
                    f"{m.yaw_rate_sign_changes} | {counter_steer(flight):.2f} | "
                    f"{m.cross_track_rms_m:.3f} | {view['asked']:.2f} | "
                    f"{view['commanded']:.2f} | {view['achieved']:.2f} | "
                    f"{view['apex_e_l']:+.3f} |")
                print(lines[-1], flush=True)
    print("\n" + "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
