"""The dependency direction is a rule, not a habit.

    service -> neurotrack.link -> neurotrack (core) <- neurotrack.link <- sim
    service -> neurotrack (core) <- sim

The core (``neurotrack/*.py``) is pure and imports neither the link layer
(``neurotrack/link/``) nor the daemon or the simulator; the link layer may do I/O
but imports neither the daemon nor the simulator; those two never import each other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Modules the pure core may import: the standard library minus I/O and clocks, and numpy.
CORE_FORBIDDEN = {
    "asyncio", "socket", "time", "logging", "os", "subprocess", "threading", "io", "pathlib",
    "can", "cantools", "pymavlink", "yaml", "matplotlib", "serial",
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _py_files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def _core_files() -> list[Path]:
    link = ROOT / "neurotrack" / "link"
    return [p for p in _py_files("neurotrack") if link not in p.parents]


def test_the_link_layer_is_not_counted_as_core() -> None:
    names = {str(p.relative_to(ROOT)) for p in _core_files()}
    assert "neurotrack/geometry.py" in names
    assert not any(name.startswith("neurotrack/link/") for name in names)
    assert _py_files("neurotrack/link"), "the link layer has modules"


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: p.name)
def test_core_module_does_no_io_and_imports_neither_service_nor_sim(path: Path) -> None:
    imported = {name.split(".")[0] for name in _imports(path)}
    full = _imports(path)
    if path.name in {"cli.py", "__main__.py"}:
        # The dispatcher reads argv, imports subcommands by string at run time and
        # points stdout at /dev/null when the reader of a pipe has gone.
        imported -= {"sys", "importlib", "os"}  # os: dup2 onto a closed pipe
    assert not (imported & CORE_FORBIDDEN), f"{path.name} imports {imported & CORE_FORBIDDEN}"
    assert not any(n.startswith(("neurotrack.service", "neurotrack.sim")) for n in full)


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: p.name)
def test_core_module_never_imports_the_link_layer(path: Path) -> None:
    relative = {node.module for node in ast.walk(ast.parse(path.read_text()))
                if isinstance(node, ast.ImportFrom) and node.level > 0 and node.module}
    assert not any(n == "neurotrack.link" or n.startswith("neurotrack.link.")
                   for n in _imports(path)), f"{path.name} imports neurotrack.link"
    assert not any(n == "link" or n.startswith("link.") for n in relative)


@pytest.mark.parametrize("path", _py_files("neurotrack/link"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_link_module_imports_neither_service_nor_sim(path: Path) -> None:
    full = _imports(path)
    assert not any(n.startswith(("neurotrack.service", "neurotrack.sim")) for n in full)
    relative = {node.level for node in ast.walk(ast.parse(path.read_text()))
                if isinstance(node, ast.ImportFrom) and node.level > 1}
    assert not relative, f"{path.name} reaches out of the link package relatively"


@pytest.mark.parametrize("path", _py_files("service"), ids=lambda p: str(p.relative_to(ROOT)))
def test_service_never_imports_sim(path: Path) -> None:
    assert not any(n.startswith("neurotrack.sim") for n in _imports(path))


@pytest.mark.parametrize("path", _py_files("sim"), ids=lambda p: str(p.relative_to(ROOT)))
def test_sim_never_imports_service(path: Path) -> None:
    assert not any(n.startswith("neurotrack.service") for n in _imports(path))
