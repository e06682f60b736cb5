"""The ``neurotrack`` command: a dispatcher and nothing else.

Each subcommand lives with the package that owns it and is imported only when
it is run, by name from the table below (the lazy-table pattern of python-can's
``can/interfaces/__init__.py``). So the core package imports neither the daemon
nor the simulator, and ``neurotrack run`` on a rover never imports matplotlib,
cantools or the simulator.

    run, upload, mission, status        -> neurotrack.service.cli
    sim, simulate, paper, tune, demo, plot -> neurotrack.sim.cli
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence

# subcommand -> (module, one-line help). The module exposes main(argv) -> int.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("neurotrack.service.cli", "run the companion daemon (usually under systemd)"),
    "upload": ("neurotrack.service.cli", "upload a waypoint file to the daemon and verify it"),
    "mission": ("neurotrack.service.cli", "download or clear the daemon's mission"),
    "status": ("neurotrack.service.cli", "show the daemon's state, tracking error and counters"),
    "sim": ("neurotrack.sim.cli", "run the SITL rover (MAVLink and/or CAN)"),
    "simulate": ("neurotrack.sim.cli", "run a scenario file offline and print its metrics"),
    "paper": ("neurotrack.sim.cli", "reproduce the paper's section 3 (figures + metrics)"),
    "tune": ("neurotrack.sim.cli", "sweep tracker gains for a rover's limits (batch simulator)"),
    "demo": ("neurotrack.sim.cli", "simulator + daemon + upload, end to end, in one command"),
    "plot": ("neurotrack.sim.cli", "figures from a daemon run log or a simulator log"),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: neurotrack COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "Run 'neurotrack COMMAND --help' for a command's options."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``neurotrack`` console script; returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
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
    module = importlib.import_module(COMMANDS[name][0])
    entry: Callable[[str, list[str]], int] = module.main
    return entry(name, args[1:])


if __name__ == "__main__":
    sys.exit(main())
