"""Every option of every command says what it does in ``--help``."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from neurotrack.cli import COMMANDS

# command -> (module, parser builder); plot has two (logs, mission files)
PARSERS: dict[str, tuple[str, Callable[[Any], argparse.ArgumentParser]]] = {
    "run": ("neurotrack.service.cli.run", lambda m: m._parser("run")),
    "upload": ("neurotrack.service.cli.upload", lambda m: m._upload_parser()),
    "mission": ("neurotrack.service.cli.upload", lambda m: m._mission_parser()),
    "status": ("neurotrack.service.cli.status", lambda m: m._parser("status")),
    "config": ("neurotrack.service.cli.config_cmd", lambda m: m._parser("config")),
    "sim": ("neurotrack.sim.sim_cli", lambda m: m.build_parser()),
    "simulate": ("neurotrack.sim.offline", lambda m: m._parser("simulate")),
    "paper": ("neurotrack.sim.paper", lambda m: m._parser("paper")),
    "tune": ("neurotrack.sim.tune", lambda m: m._parser("tune")),
    "demo": ("neurotrack.sim.demo", lambda m: m._parser("demo")),
    "plot": ("neurotrack.sim.plot_cli", lambda m: m._parser("plot")),
    "plot MISSION_FILE": ("neurotrack.service.cli.preview", lambda m: m._parser("plot")),
}


def _actions(name: str, parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.Action]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, subparser in action.choices.items():
                yield from _actions(f"{name} {sub}", subparser)
        elif not isinstance(action, argparse._HelpAction):
            yield name, action


def test_every_command_is_checked() -> None:
    assert {name.split()[0] for name in PARSERS} == set(COMMANDS)


@pytest.mark.parametrize("command", sorted(PARSERS))
def test_every_option_has_help_text(command: str) -> None:
    module, build = PARSERS[command]
    parser = build(importlib.import_module(module))
    missing = [f"{name} {'/'.join(a.option_strings) or a.dest}"
               for name, a in _actions(command, parser) if not a.help]
    assert missing == []
