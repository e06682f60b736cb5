"""Subcommands owned by the simulator package: sim, simulate, paper, tune, demo, plot.

Each lives in its own module, imported only when its command runs (matplotlib,
for one, is imported only by the commands that draw).
"""

from __future__ import annotations

import importlib

# command -> module (relative to this package) exposing main(command, argv) -> int
_MODULES = {
    "sim": ".sim_cli",
    "simulate": ".offline",
    "paper": ".paper",
    "tune": ".tune",
    "demo": ".demo",
    "plot": ".plot_cli",
}


def main(command: str, argv: list[str]) -> int:
    """Run one of this package's subcommands; returns the exit status."""
    module = importlib.import_module(_MODULES[command], __package__)
    status: int = module.main(command, argv)
    return status
