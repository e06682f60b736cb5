"""The ``neurotrack`` command: a dispatcher and nothing else.

Each subcommand lives with the package that owns it and is imported only when
it is run, by name from the table below (the lazy-table pattern of python-can's
``can/interfaces/__init__.py``). So the core package imports neither the daemon
nor the simulator, and ``neurotrack run`` on a rover never imports matplotlib,
cantools or the simulator.

    run, upload, mission, status, config   -> neurotrack.service.cli
    sim, simulate, paper, tune, demo, plot -> neurotrack.sim.cli
    plot MISSION_FILE (a path preview)     -> neurotrack.service.cli

Whatever the subcommand, Ctrl-C ends it with exit status 130 and one line, not a
KeyboardInterrupt traceback, and a closed pipe (``neurotrack -h | head -2``) ends it
quietly with 141, as a process killed by SIGPIPE would (Python ignores SIGPIPE, so
without this the write raises BrokenPipeError).
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence

# subcommand -> (module, one-line help). The module exposes main(argv) -> int.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("neurotrack.service.cli", "run the companion daemon (usually under systemd)"),
    "upload": ("neurotrack.service.cli", "upload a waypoint file to the daemon and verify it"),
    "mission": ("neurotrack.service.cli",
                "download, clear or set-current: the daemon's mission"),
    "status": ("neurotrack.service.cli",
               "the daemon and its vehicle: state and reason, mode, position, item, links"),
    "config": ("neurotrack.service.cli",
               "the config template and systemd unit; check a config file"),
    "sim": ("neurotrack.sim.cli", "run the SITL rover (MAVLink and/or CAN)"),
    "simulate": ("neurotrack.sim.cli", "run a scenario file offline and print its metrics"),
    "paper": ("neurotrack.sim.cli", "reproduce the paper's section 3 (figures + metrics)"),
    "tune": ("neurotrack.sim.cli", "sweep tracker gains for a rover's limits (batch simulator)"),
    "demo": ("neurotrack.sim.cli", "simulator + daemon + upload, end to end, in one command"),
    "plot": ("neurotrack.sim.cli",
             "figures from a run or simulator log; a mission file's path, before driving"),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: neurotrack COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "Run 'neurotrack COMMAND --help' for a command's options."]
    return "\n".join(lines)


EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a Ctrl-C
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``neurotrack`` console script; returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            status = _dispatch(args)
        except SystemExit as exc:  # argparse's --help and usage errors end this way
            status = _exit_status(exc.code)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        return status
    except KeyboardInterrupt:
        print(f"\nneurotrack {args[0] if args else ''}: interrupted".rstrip(), file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader went away (`| head`). Point stdout at /dev/null so the final
        # flush at exit cannot raise again, and end as SIGPIPE would have.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE


def _exit_status(code: object) -> int:
    if code is None or isinstance(code, int):
        return code or 0
    print(code, file=sys.stderr)  # sys.exit("message"): Python prints it and exits 1
    return 1


def _dispatch(args: list[str]) -> int:
    if not args or args[0] in {"-h", "--help", "help"}:
        print(_usage())
        return 0 if args else 2
    if args[0] in {"-V", "--version"}:
        from neurotrack import __version__

        print(f"neurotrack {__version__}")
        return 0
    name = args[0]
    if name not in COMMANDS:
        print(f"neurotrack: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    owner = COMMANDS[name][0]
    if name == "plot":
        kinds = {_plot_kind(arg) for arg in _positionals(args[1:])}
        if kinds == {"mission"}:
            owner = MISSION_PLOT
        elif len(kinds) > 1:
            print("neurotrack plot: give either logs or mission files, not both",
                  file=sys.stderr)
            return 2
    module = importlib.import_module(owner)
    entry: Callable[[str, list[str]], int] = module.main
    return entry(name, args[1:])


# ``plot`` draws a run or simulator log (the simulator's command) or previews the
# path of a mission file (the daemon's, which owns the mission readers).
MISSION_PLOT = "neurotrack.service.cli"
_MISSION_SUFFIXES = (".waypoints", ".wpl", ".plan", ".yaml", ".yml")


_WAYPOINT_COLUMNS = frozenset({"x", "y", "lat", "lon", "alt", "hold_s", "accept_radius_m"})


def _waypoint_header(columns: set[str]) -> bool:
    return columns <= _WAYPOINT_COLUMNS and ({"x", "y"} <= columns or {"lat", "lon"} <= columns)


_VALUE_OPTIONS = frozenset({"-o", "--output", "--config", "--start", "--format"})


def _positionals(args: list[str]) -> list[str]:
    """The file arguments of ``plot`` (not options, not the values options take)."""
    out: list[str] = []
    skip = False
    for arg in args:
        if skip:
            skip = False
        elif arg in _VALUE_OPTIONS:
            skip = True
        elif not arg.startswith("-"):
            out.append(arg)
    return out


def _plot_kind(arg: str) -> str:
    """"mission" for a mission file, "log" for anything else (a log, an option's value).

    A .csv is a waypoint file when its header has only waypoint columns (``x,y`` or
    ``lat,lon``, and ``alt``, ``hold_s``, ``accept_radius_m``), else a log.
    """
    lower = arg.lower()
    if lower.endswith(_MISSION_SUFFIXES):
        return "mission"
    if not lower.endswith(".csv"):
        return "log"
    try:
        with open(arg, encoding="utf-8-sig") as handle:
            for line in handle:
                if line.strip() and not line.lstrip().startswith("#"):
                    columns = {c.strip() for c in line.split(",")}
                    return "mission" if _waypoint_header(columns) else "log"
    except (OSError, UnicodeDecodeError):
        pass
    return "log"  # unreadable: the log plotter says why


if __name__ == "__main__":
    sys.exit(main())
