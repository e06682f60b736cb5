"""The daemon package's command-line front ends: run, upload, mission, status, config and
``plot`` for a mission file (the path preview; run logs are the simulator's plot).

Each lives in its own module, imported only when its command runs, so that
``neurotrack status`` does not pay for the daemon's imports and vice versa.
"""

from __future__ import annotations

import importlib

# command -> module (relative to this package) exposing main(command, argv) -> int
_MODULES = {
    "run": ".run",
    "upload": ".upload",
    "mission": ".upload",
    "status": ".status",
    "config": ".config_cmd",
    "plot": ".preview",  # plot MISSION_FILE (the dispatcher sends logs to the simulator's)
}


def main(command: str, argv: list[str]) -> int:
    """Run one of this package's subcommands; returns the exit status."""
    module = importlib.import_module(_MODULES[command], __package__)
    status: int = module.main(command, argv)
    return status
