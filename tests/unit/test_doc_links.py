"""The docs only point at things that exist: links, files, tests, modules and commands.

Every Markdown file in the repository is read. A relative link must resolve inside the
repository; a path it names (``service/mavlink/link.py``, ``tests/unit/test_x.py::test_y``)
must exist, and a test it names must be defined there; a dotted module
(``neurotrack.service.mission.client``, ``neurotrack.sim.runner.Simulator``) must import
and hold the name; a ``neurotrack`` command it shows must be a real subcommand.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest
from neurotrack.service import daemon
from neurotrack.service.mavlink.telemetry import NAMES as TELEMETRY_NAMES

from neurotrack.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
SKIP_DIRS = {".venv", ".git", "build", "node_modules"}
DOCS = sorted(p for p in ROOT.rglob("*.md")
              if not SKIP_DIRS.intersection(p.relative_to(ROOT).parts)
              and not any(part.startswith(".") or part.endswith(".egg-info")
                          for part in p.relative_to(ROOT).parts))
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
COMMAND = re.compile(r"^\s*(?:\$\s+)?neurotrack ([a-z-]+)", re.MULTILINE)
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)
TOP = "docs|deploy|sim|service|neurotrack|tests|benchmarks|paper"
# A repository path (or one climbing out with ../), optionally ::test_or_class.
PATH = re.compile(
    rf"(?<![\w./-])((?:\.\./)+[\w.-][\w./*-]*[\w*]|(?:{TOP})/[\w./*-]*[\w*])(?:::(\w+))?")
MODULE = re.compile(r"(?<![\w./-])neurotrack(?:\.\w+)+")
FILE_SUFFIXES = {"yaml", "yml", "git", "dbc", "json", "csv", "md", "py", "png", "txt"}


def _inside_repo(path: Path) -> bool:
    return path == ROOT or ROOT in path.parents


def broken_links(text: str, folder: Path) -> list[str]:
    """Relative links (from ``folder``) that do not resolve to a file inside the repository."""
    out = []
    for target in LINK.findall(text):
        if "://" in target or target.startswith("mailto:"):
            continue
        resolved = (folder / target).resolve()
        if not (resolved.exists() and _inside_repo(resolved)):
            out.append(target)
    return out


def broken_paths(text: str, folder: Path) -> list[str]:
    """Named paths that are missing or outside the repository, and named tests not defined
    (``../`` paths are relative to ``folder``, the others to the repository root)."""
    out = []
    for match in PATH.finditer(text):
        path, name = match.group(1), match.group(2)
        base = folder if path.startswith("..") else ROOT
        if "*" in path:  # a glob names at least one file
            if not any(_inside_repo(p.resolve()) for p in base.glob(path)):
                out.append(path)
            continue
        resolved = (base / path).resolve()
        if not (resolved.exists() and _inside_repo(resolved)):
            out.append(path)
        elif name is not None and resolved.is_file() and not re.search(
                rf"^\s*(?:async\s+)?(?:def|class)\s+{name}\b", resolved.read_text(), re.MULTILINE):
            out.append(f"{path}::{name}")
    return out


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 1, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def broken_modules(text: str) -> list[str]:
    """Dotted ``neurotrack.*`` names that do not import (file names like neurotrack.yaml aside)."""
    names = {m.group(0).rstrip(".") for m in MODULE.finditer(text)}
    return sorted(n for n in names
                  if n.rsplit(".", 1)[-1] not in FILE_SUFFIXES and not _resolves(n))


def _ids(path: Path) -> str:
    return str(path.relative_to(ROOT))


def test_the_docs_are_found() -> None:
    names = {_ids(d) for d in DOCS}
    assert {"README.md", "docs/CLI.md", "docs/SIMULATOR.md", "deploy/INSTALL.md"} <= names


@pytest.mark.parametrize("doc", DOCS, ids=_ids)
def test_every_relative_link_resolves_inside_the_repository(doc: Path) -> None:
    assert broken_links(doc.read_text(), doc.parent) == [], f"{_ids(doc)}: missing or outside"


@pytest.mark.parametrize("doc", DOCS, ids=_ids)
def test_every_path_and_test_a_doc_names_exists(doc: Path) -> None:
    assert broken_paths(doc.read_text(), doc.parent) == [], f"{_ids(doc)}: missing paths/tests"


@pytest.mark.parametrize("doc", DOCS, ids=_ids)
def test_every_module_a_doc_names_imports(doc: Path) -> None:
    assert broken_modules(doc.read_text()) == [], f"{_ids(doc)}: modules that do not exist"


def commands_shown(text: str) -> set[str]:
    """Subcommands shown: in a code block with ``$`` prompts only the prompted lines
    (the rest is output), elsewhere every line that starts with ``neurotrack``."""
    shown: set[str] = set()
    for block in FENCE.findall(text):
        lines = block.splitlines()
        if any(line.lstrip().startswith("$ ") for line in lines):
            lines = [line for line in lines if line.lstrip().startswith("$ ")]
        shown |= set(COMMAND.findall("\n".join(lines)))
    return shown | set(COMMAND.findall(FENCE.sub("", text)))


@pytest.mark.parametrize("doc", DOCS, ids=_ids)
def test_every_command_shown_exists(doc: Path) -> None:
    shown = commands_shown(doc.read_text())
    assert shown <= set(COMMANDS), f"{doc.name} shows unknown commands {shown - set(COMMANDS)}"


def test_the_checks_catch_a_broken_link_path_test_module_and_command() -> None:
    folder = ROOT / "docs"  # as if the sample were a page in docs/
    sample = (
        "See [gone](gone.md), [out](../../outside.md) and [ok](../README.md).\n"
        "Code: `service/mavlink/nowhere.py`, `service/daemon.py`, `../../shared/X.md`,\n"
        "`tests/unit/test_doc_links.py::test_not_defined_anywhere`,\n"
        "`tests/unit/test_doc_links.py::test_the_docs_are_found`, `sim/data/*.nothing`.\n"
        "Modules: `neurotrack.service.nowhere`, `neurotrack.sim.runner.Simulator`,\n"
        "`neurotrack.sim.runner.NoSuchThing`, deploy/neurotrack.yaml, neurotrack.yaml.\n"
        "```\n$ neurotrack status\nneurotrack daemon 1/191\n```\nneurotrack nosuch --x\n")
    assert broken_links(sample, folder) == ["gone.md", "../../outside.md"]
    assert broken_paths(sample, folder) == [
        "../../outside.md", "service/mavlink/nowhere.py", "../../shared/X.md",
        "tests/unit/test_doc_links.py::test_not_defined_anywhere", "sim/data/*.nothing"]
    assert broken_modules(sample) == ["neurotrack.service.nowhere",
                                      "neurotrack.sim.runner.NoSuchThing"]
    assert commands_shown(sample) == {"status", "nosuch"}


def test_cli_page_documents_every_command() -> None:
    text = (ROOT / "docs" / "CLI.md").read_text()
    undocumented = [name for name in COMMANDS if f"\n## {name}\n" not in text]
    assert not undocumented


# -------------------------------------------------- facts the docs repeat from the code


@pytest.mark.parametrize("name", ["docs/ARCHITECTURE.md", "docs/MAVLINK.md"])
def test_the_telemetry_docs_list_exactly_the_names_the_daemon_sends(name: str) -> None:
    listed = set(re.findall(r"\bNT_[A-Z]+\b", (ROOT / name).read_text()))
    assert listed == set(TELEMETRY_NAMES)


def test_the_daemon_docstring_gives_the_mission_poll_rate_it_runs_at() -> None:
    assert daemon.__doc__ is not None
    assert f"MISSION_POLL_HZ ({daemon.MISSION_POLL_HZ:g} Hz)" in daemon.__doc__
