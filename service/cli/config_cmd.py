"""``neurotrack config``: the files a rover needs, from the installed package, and a check.

::

    neurotrack config --defaults       the commented config template (deploy/neurotrack.yaml)
    neurotrack config --systemd-unit   the systemd unit (deploy/neurotrack.service)
    neurotrack config check FILE...    validate config files as `neurotrack run` would

Both files ship inside the package (``neurotrack/service/data/``; ``deploy/`` links to
them), so a rover installed from a wheel, without a source checkout, has them.

``check`` does what ``neurotrack run`` does before it opens any link: it reads and
validates the file (every problem, with its dotted key) and builds, without opening
it, the transport its ``link.url`` names (a CAN link loads its DBC and checks the
frame and signal names there). Exit status: 0 every file is valid, 2 otherwise
(each problem listed, or the file that cannot be read).
"""

from __future__ import annotations

import argparse
import importlib.resources
import sys
from pathlib import Path

from neurotrack.link.clock import ScaledClock

from ..config import Config, load_config
from ..errors import ConfigError, InitializationError
from ..transports.registry import make_transport

EXIT_OK, EXIT_BAD_CONFIG = 0, 2
DATA = ("neurotrack.service", "data")
TEMPLATE = "neurotrack.yaml"
UNIT = "neurotrack.service"


def packaged_text(name: str) -> str:
    """A file shipped in ``neurotrack/service/data/``."""
    return importlib.resources.files(DATA[0]).joinpath(DATA[1], name).read_text(encoding="utf-8")


def _parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Print the config template or the systemd unit that ship with this "
                    "package, or check config files the way `neurotrack run` does.",
        epilog="examples: neurotrack config --defaults > neurotrack.yaml; "
               "neurotrack config check /etc/neurotrack/neurotrack.yaml")
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument("--defaults", action="store_true",
                       help="print the commented config template: every key, its unit, range "
                            "and default (the file deploy/neurotrack.yaml)")
    shown.add_argument("--systemd-unit", action="store_true",
                       help="print the systemd unit (deploy/neurotrack.service)")
    sub = parser.add_subparsers(dest="action", metavar="check")
    check = sub.add_parser("check", help="validate config files as `neurotrack run` does",
                           description="Validate config files as `neurotrack run` does before "
                                       "it opens a link; every problem is listed.")
    check.add_argument("files", nargs="+", type=Path, metavar="FILE",
                       help="a YAML config file")
    return parser


def summary(config: Config) -> str:
    """What a valid config will do, in one line."""
    gcs = config.link.gcs_url or "none"
    return (f"link {config.link.url}, ground station {gcs}, controller "
            f"{config.controller.type} at {config.loop.rate_hz:g} Hz, auto_engage "
            f"{'on' if config.link.auto_engage else 'off'}")


def check(path: Path) -> tuple[int, str]:
    """Validate one file; returns (exit status, what to print)."""
    try:
        config = load_config(path)
        make_transport(config, ScaledClock())  # a CAN link's DBC, a backend's import
    except ConfigError as exc:  # a backend's check (the DBC) does not know the file
        return EXIT_BAD_CONFIG, str(exc) if exc.source else f"{path}: {exc}"
    except InitializationError as exc:
        return EXIT_BAD_CONFIG, f"{path}: {exc}"
    return EXIT_OK, f"{path}: ok ({summary(config)})"


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack config``; returns the exit status."""
    parser = _parser(command)
    args = parser.parse_args(argv)
    if args.action == "check" and (args.defaults or args.systemd_unit):
        parser.error("check takes no --defaults or --systemd-unit")
    if args.defaults:
        sys.stdout.write(packaged_text(TEMPLATE))
        return EXIT_OK
    if args.systemd_unit:
        sys.stdout.write(packaged_text(UNIT))
        return EXIT_OK
    if args.action != "check":
        parser.print_usage(sys.stderr)
        print(f"neurotrack {command}: say --defaults, --systemd-unit or check FILE",
              file=sys.stderr)
        return EXIT_BAD_CONFIG
    status = EXIT_OK
    for path in args.files:
        code, text = check(path)
        print(text, file=sys.stdout if code == EXIT_OK else sys.stderr)
        status = max(status, code)
    return status
