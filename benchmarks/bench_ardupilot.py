"""neurotrack against ArduPilot's own AUTO mode, on ArduPilot's real Rover SITL.

For each model (``rover``: a car; ``rover-skid``: skid steering) and each cruise
speed, one mission is flown twice on a fresh SITL each time:

* **neurotrack**: the real ``neurotrack run`` on SERIAL1 with the stock
  ``deploy/neurotrack.yaml`` (only the link URLs changed, ``--state-dir``, plus
  ``--set`` edits: by default ``link.stream_rate_hz: 40``, because the stock 50 Hz
  is DENIED by ArduPilot, issue 8), the mission uploaded with ``neurotrack upload``
  and engaged as an operator would (GUIDED, then arm, from a ground station);
* **AUTO**: the same waypoints uploaded to ArduPilot's own mission, WP_SPEED = the
  cruise speed, AUTO, arm.

Everything in the table comes from ArduPilot's own reports on the observer's link
(SIMSTATE true position, GLOBAL_POSITION_INT; ``tests/ardupilot/judge.py`` defines
each metric), never from the daemon. ``ratio`` = neurotrack / AUTO. The timing
lines under the table say how faithful the accelerated run was: ArduPilot's
achieved speed-up, and the daemon's pose ages and missed ticks while tracking.

    python benchmarks/bench_ardupilot.py [--models rover,rover-skid] [--cruise 0.8,2.0]
        [--mission square|octagon] [--speedup 5] [--engage operator|auto]
        [--set KEY=VALUE ...] [--only neurotrack|auto] [--markdown]
        [--kinds neural,neural_bounded,backstepping]

``--kinds``: the scoreboard (issue 13 item 6). Each tracker kind is flown with its
default gains (``controller.type`` = the kind) beside one AUTO run, for every
model and cruise speed; one table per model and speed, each neurotrack cell with its
ratio to AUTO in brackets. Any subset of kinds, models and speeds runs alone, so
iterating on one cell is one flight (``--only neurotrack`` leaves AUTO out).

A cruise speed other than the stock 0.8 m/s sets ``path.cruise_speed_mps`` and, if
needed, ``limits.max_speed_mps`` to it (the config refuses a cruise above the
speed limit), and ``path.max_lead_m`` to the least that lets the governor reach it
(``neurotrack.governor.lead_needed_m``; the config refuses a cruise the governor's
braking curve would cap). ``--set link.stream_rate_hz=50`` flies the stock config (the daemon
negotiates 40 Hz itself since issue 8 item 2). Needs ArduPilot's SITL
(``$ARDUPILOT_SITL`` or ``../shared/ardupilot``); without it, it says so and exits 0.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from neurotrack.governor import lead_needed_m, reachable_speed_mps  # noqa: E402
from tests.ardupilot.flights import (  # noqa: E402 - after the path set-up
    Flight,
    achieved_speedup,
    daemon_timing,
    fly_auto,
    fly_daemon,
)
from tests.ardupilot.judge import RunMetrics  # noqa: E402
from tests.ardupilot.missions import MISSIONS, Mission  # noqa: E402
from tests.ardupilot.procs import DROP, ArduPilotDist, find_ardupilot  # noqa: E402

STOCK_CRUISE_MPS = 0.8
STOCK_MAX_SPEED_MPS = 1.0
STOCK_MAX_LEAD_M = 1.0
STOCK_PATH_ACCEL_MPS2 = 0.5
# The scoreboard's rows (issue 13 item 6): (label, RunMetrics attribute, format).
SCORE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("cross-track RMS [m]", "cross_track_rms_m", ".3f"),
    ("worst waypoint miss [m]", "worst_waypoint_miss_m", ".2f"),
    ("stop error [m]", "stop_distance_m", ".2f"),
    ("mission time [s]", "mission_time_s", ".1f"),
    ("arming to motion [s]", "engage_to_motion_s", ".1f"),
    ("yaw-rate sign changes", "yaw_rate_sign_changes", "d"),
    ("max \\|dv/dt\\| [m/s^2]", "max_abs_dv_dt_mps2", ".2f"),
)
ROWS: tuple[tuple[str, str, str], ...] = (
    ("cross-track RMS, whole run [m]", "cross_track_rms_m", ".3f"),
    ("cross-track RMS, 4 m or more from waypoints [m]", "cross_track_rms_away_m", ".3f"),
    ("worst waypoint miss [m]", "worst_waypoint_miss_m", ".2f"),
    ("final stop from last waypoint [m]", "stop_distance_m", ".2f"),
    ("mission time, engage to stop [s]", "mission_time_s", ".1f"),
    ("engage (armed in GUIDED/AUTO) to first motion [s]", "engage_to_motion_s", ".1f"),
    ("yaw-rate sign changes (over 0.1 rad/s)", "yaw_rate_sign_changes", "d"),
    ("max |dv/dt| over 0.25 s [m/s^2]", "max_abs_dv_dt_mps2", ".2f"),
    ("waypoints passed within 0.3 m", "waypoints_passed", "d"),
    ("distance driven, engage to stop [m]", "distance_m", ".2f"),
    ("mean speed, first motion to stop [m/s]", "moving_speed_mps", ".3f"),
)


def _edits(cruise_mps: float, sets: dict[str, object]) -> dict[str, object]:
    edits: dict[str, object] = {"link.stream_rate_hz": 40.0}
    if cruise_mps != STOCK_CRUISE_MPS:
        edits["path.cruise_speed_mps"] = cruise_mps
        if cruise_mps > STOCK_MAX_SPEED_MPS:
            edits["limits.max_speed_mps"] = cruise_mps
        if cruise_mps > reachable_speed_mps(STOCK_PATH_ACCEL_MPS2, STOCK_MAX_LEAD_M):
            needed = lead_needed_m(cruise_mps, STOCK_PATH_ACCEL_MPS2)
            edits["path.max_lead_m"] = math.ceil(needed * 10.0) / 10.0
    edits.update(sets)
    return edits


def _value(metrics: RunMetrics | None, attr: str) -> float | None:
    if metrics is None:
        return None
    value = getattr(metrics, attr)
    return None if value is None else float(value)


def _cell(value: float | None, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(int(value) if fmt == "d" else value, fmt)


def _ratio(ours: float | None, theirs: float | None) -> str:
    if ours is None or theirs is None or math.isnan(ours) or math.isnan(theirs) or theirs == 0:
        return "-"
    return f"{ours / theirs:.2f}"


def table(columns: Sequence[tuple[str, Flight | None, Flight | None]], markdown: bool) -> str:
    """Rows = metrics; per column group: neurotrack, AUTO, ratio."""
    header = ["metric"]
    for name, _, _ in columns:
        header += [f"neurotrack, {name}", f"AUTO, {name}", "ratio"]
    body = []
    for label, attr, fmt in ROWS:
        row = [label]
        for _, ours, theirs in columns:
            a = _value(ours.metrics() if ours else None, attr)
            b = _value(theirs.metrics() if theirs else None, attr)
            row += [_cell(a, fmt), _cell(b, fmt), _ratio(a, b)]
        body.append(row)
    if markdown:
        lines = ["| " + " | ".join(header) + " |",
                 "|---|" + "---:|" * (len(header) - 1)]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    fmt_row = "  ".join(f"{{:<{widths[0]}}}" if i == 0 else f"{{:>{w}}}"
                        for i, w in enumerate(widths))
    return "\n".join(fmt_row.format(*r) for r in [header, *body])


def scoreboard(model: str, cruise_mps: float, kinds: Sequence[tuple[str, Flight | None]],
               auto: Flight | None, markdown: bool) -> str:
    """One model and speed: a column per tracker kind, then AUTO; ratios in brackets."""
    header = [f"{model}, {cruise_mps:g} m/s", *(k for k, _ in kinds), "AUTO"]
    theirs = auto.metrics() if auto else None
    body = []
    for label, attr, fmt in SCORE_ROWS:
        b = _value(theirs, attr)
        row = [label if markdown else label.replace("\\", "")]
        for _, flight in kinds:
            a = _value(flight.metrics() if flight else None, attr)
            ratio = _ratio(a, b)
            cell = _cell(a, fmt)
            if flight is not None and not flight.finished:
                cell += " (did not finish)"
            row.append(cell if ratio == "-" else f"{cell} ({ratio})")
        row.append(_cell(b, fmt))
        body.append(row)
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    fmt_row = "  ".join(f"{{:<{widths[0]}}}" if i == 0 else f"{{:>{w}}}"
                        for i, w in enumerate(widths))
    return "\n".join(fmt_row.format(*r) for r in [header, *body])


def kind_edits(kind: str) -> dict[str, object]:
    """The stock config's controller section turned into ``kind`` with its default gains:
    the type set, the stock gains another kind does not have dropped."""
    from neurotrack.controllers import tracker_gains

    stock = yaml.safe_load((ROOT / "deploy" / "neurotrack.yaml").read_text())["controller"]
    valid = set(tracker_gains(kind))
    edits: dict[str, object] = {"controller.type": kind}
    edits.update({f"controller.{g}": DROP for g in stock if g != "type" and g not in valid})
    return edits


def run_scoreboard(dist: ArduPilotDist, tmp: Path, args: argparse.Namespace,
                   mission: Mission, sets: dict[str, object]) -> None:
    kinds = [k for k in args.kinds.split(",") if k]
    for cruise_mps in (float(c) for c in args.cruise.split(",")):
        for model in args.models.split(","):
            flown: list[tuple[str, Flight | None]] = []
            flights: list[Flight] = []
            for kind in kinds if args.only in (None, "neurotrack") else []:
                edits = {**_edits(cruise_mps, sets), **kind_edits(kind)}
                began = time.monotonic()
                try:
                    flight = fly_daemon(dist, tmp / f"nt-{kind}-{model}-{cruise_mps:g}",
                                        model=model, speedup=args.speedup, mission=mission,
                                        cruise_mps=cruise_mps, edits=edits,
                                        auto_engage=args.engage == "auto")
                except (AssertionError, OSError, TimeoutError) as exc:  # one cell, not the run
                    print(f"  {kind} {model} {cruise_mps:g} m/s: no flight: "
                          f"{str(exc)[:400]}", flush=True)
                    flown.append((kind, None))
                    continue
                flight.wall_s = time.monotonic() - began
                flight.label = kind
                flown.append((kind, flight))
                flights.append(flight)
            auto = None
            if args.only in (None, "auto"):
                began = time.monotonic()
                auto = fly_auto(dist, tmp / f"auto-{model}-{cruise_mps:g}", model=model,
                                speedup=args.speedup, mission=mission, cruise_mps=cruise_mps)
                auto.wall_s = time.monotonic() - began
                flights.append(auto)
            print(f"\n{mission.name} ({len(mission.waypoints_enu)} waypoints, "
                  f"{mission.length_m:.0f} m), {model}, cruise {cruise_mps:g} m/s, ArduPilot "
                  f"SITL at {args.speedup:g}x, engage: {args.engage}; daemon config edits "
                  f"beyond the links and controller.type: {_edits(cruise_mps, sets)}")
            print(scoreboard(model, cruise_mps, flown, auto, args.markdown))
            print("\n".join(timing_lines(flights)), flush=True)


def timing_lines(flights: Sequence[Flight]) -> list[str]:
    out = []
    for f in flights:
        line = (f"  {f.label:10} {f.model:10} finished={'yes' if f.finished else 'NO'}  "
                f"ArduPilot speed-up achieved {achieved_speedup(f.observer):.2f}x  "
                f"wall {f.wall_s:.0f} s")
        if f.daemon_state_dir is not None:
            t = daemon_timing(f.daemon_state_dir, f.daemon_log)
            if t is not None:
                line += (f"  pose age p50/p99/max {t.pose_age_p50_s * 1e3:.0f}/"
                         f"{t.pose_age_p99_s * 1e3:.0f}/{t.pose_age_max_s * 1e3:.0f} ms"
                         f"  missed ticks {t.missed_ticks}  stale-pose stops {t.stale_stops}")
        out.append(line)
    return out


def fly_pair(dist: ArduPilotDist, tmp: Path, args: argparse.Namespace, model: str,
             cruise_mps: float, mission: Mission,
             sets: dict[str, object]) -> tuple[Flight | None, Flight | None]:
    ours = theirs = None
    if args.only in (None, "neurotrack"):
        began = time.monotonic()
        ours = fly_daemon(dist, tmp / f"nt-{model}-{cruise_mps:g}", model=model,
                          speedup=args.speedup, mission=mission, cruise_mps=cruise_mps,
                          edits=_edits(cruise_mps, sets), auto_engage=args.engage == "auto")
        ours.wall_s = time.monotonic() - began
    if args.only in (None, "auto"):
        began = time.monotonic()
        theirs = fly_auto(dist, tmp / f"auto-{model}-{cruise_mps:g}", model=model,
                          speedup=args.speedup, mission=mission, cruise_mps=cruise_mps)
        theirs.wall_s = time.monotonic() - began
    return ours, theirs


def _parse_sets(items: Sequence[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set wants KEY=VALUE, got {item!r}")
        out[key] = yaml.safe_load(value)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", default="rover,rover-skid")
    parser.add_argument("--cruise", default="0.8", help="cruise speeds [m/s], comma-separated")
    parser.add_argument("--mission", choices=sorted(MISSIONS), default="square")
    parser.add_argument("--speedup", type=float, default=5.0)
    parser.add_argument("--engage", choices=("operator", "auto"), default="operator")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a further config edit for the daemon (dotted key)")
    parser.add_argument("--only", choices=("neurotrack", "auto"))
    parser.add_argument("--markdown", action="store_true")
    parser.add_argument("--keep", type=Path, help="keep the run folders here")
    parser.add_argument("--kinds", help="the scoreboard: these tracker kinds (controller.type), "
                        "comma-separated, each against AUTO")
    args = parser.parse_args(argv)
    dist = find_ardupilot()
    if isinstance(dist, str):  # `make bench` runs every script: skip, do not fail
        print(f"bench_ardupilot skipped: {dist}")
        return 0
    mission = MISSIONS[args.mission]
    sets = _parse_sets(args.set)
    with tempfile.TemporaryDirectory(prefix="bench-ardupilot-") as scratch:
        tmp = args.keep if args.keep is not None else Path(scratch)
        if args.kinds:
            run_scoreboard(dist, tmp, args, mission, sets)
            return 0
        for cruise_mps in (float(c) for c in args.cruise.split(",")):
            columns = []
            flights: list[Flight] = []
            for model in args.models.split(","):
                ours, theirs = fly_pair(dist, tmp, args, model, cruise_mps, mission, sets)
                columns.append((model, ours, theirs))
                flights += [f for f in (ours, theirs) if f is not None]
            edits = _edits(cruise_mps, sets)
            print(f"\n{mission.name} ({len(mission.waypoints_enu)} waypoints, "
                  f"{mission.length_m:.0f} m), cruise {cruise_mps:g} m/s, ArduPilot SITL at "
                  f"{args.speedup:g}x, engage: {args.engage}; daemon config edits beyond "
                  f"the links: {edits}")
            print(table(columns, args.markdown))
            print("\n".join(timing_lines(flights)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
