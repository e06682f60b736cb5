"""Reading what a user or a stranger hands the program: bounded, and safe to report.

Every file the daemon, its tools and the simulator read goes through
:func:`read_bounded`, which reads at most the cap plus one byte, so ``/dev/zero``,
a log file or a 100 MB paste given by mistake is refused at once, naming the cap,
instead of being read until memory runs out. The caps (issue 10):

=================  =======  ==========================================
what               cap      why
=================  =======  ==========================================
config file        1 MB     the documented example is 6 KB
mission file       10 MB    2000 items of QGC WPL are ~150 KB
signing key file   1 KB     a key is 64 hex digits or 32 bytes
sim files          1 MB     a fault schedule or scenario: a few lines
=================  =======  ==========================================

:func:`load_yaml` parses YAML with libyaml's ``CSafeLoader`` where PyYAML has it
(a 100 MB document took 111 s with the pure-Python loader), after a streaming
pass over the parse events (no recursion) that refuses a document nested deeper
than ``MAX_YAML_DEPTH``, holding more than ``MAX_YAML_ALIASES`` aliases, expanding
through its aliases to more than ``MAX_YAML_NODES`` values (the "billion laughs"
bomb: shared references that explode when walked) or a scalar longer than
``MAX_YAML_SCALAR``.

:func:`clip` is how a value is shown in an error message: a bounded ``repr``
(reprlib, so a deep or self-referencing value costs constant time) cut to 80
characters.
"""

from __future__ import annotations

import reprlib
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "CONFIG_FILE_BYTES", "KEY_FILE_BYTES", "MAX_YAML_ALIASES", "MAX_YAML_DEPTH",
    "MAX_YAML_NODES", "MAX_YAML_SCALAR", "MISSION_FILE_BYTES", "SIM_FILE_BYTES", "VALUE_CHARS",
    "InputError", "check_yaml", "clip", "load_yaml", "read_bounded", "read_text_bounded",
]

CONFIG_FILE_BYTES = 1_000_000
MISSION_FILE_BYTES = 10_000_000
KEY_FILE_BYTES = 1024
SIM_FILE_BYTES = 1_000_000  # fault schedules and scenario files
VALUE_CHARS = 80
MAX_YAML_DEPTH = 64
MAX_YAML_ALIASES = 100
MAX_YAML_SCALAR = 10_000
MAX_YAML_NODES = 200_000  # values after alias expansion (2000 waypoints are ~10 000)

SafeLoader: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = VALUE_CHARS
_REPR.maxother = VALUE_CHARS
_REPR.maxlong = VALUE_CHARS


class InputError(ValueError):
    """A file cannot be read within its cap, or is not what it should be."""


def clip(value: object, limit: int = VALUE_CHARS) -> str:
    """``repr(value)`` for an error message: bounded work, at most ``limit`` characters."""
    try:
        text = _REPR.repr(value)
    except ValueError:  # an int past Python's 4300-digit str limit
        text = f"<an integer of about {int(value.bit_length() * 0.30103)} digits>" if (
            isinstance(value, int)) else f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_bounded(path: str | Path, max_bytes: int, what: str) -> bytes:
    """The bytes of a file, refused if it holds more than ``max_bytes``.

    Args:
        path: the file (``/dev/zero``, a FIFO: at most ``max_bytes + 1`` bytes are read).
        max_bytes: the cap.
        what: what the file is, for the message ("config file").

    Raises:
        InputError: it cannot be opened or read, or it is larger than the cap; the
            message names the file, and the cap.
    """
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise InputError(f"{path}: {what} larger than {_size(max_bytes)} (the cap for a {what})")
    return data


def read_text_bounded(path: str | Path, max_bytes: int, what: str,
                      encoding: str = "utf-8") -> str:
    """:func:`read_bounded`, decoded; a binary file is refused naming where it is not text.

    Raises:
        InputError: as :func:`read_bounded`, or the bytes are not ``encoding`` text.
    """
    data = read_bounded(path, max_bytes, what)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text {what}: byte {exc.start} is not {encoding}"
                         ) from None


def check_yaml(text: str, source: str) -> None:
    """Refuse YAML nested too deep, with too many aliases, or with a huge scalar.

    A streaming pass over the parser's events: no recursion and no objects built,
    so it is safe on any input that fits its file cap.

    Raises:
        InputError: naming the limit and where it was passed.
    """
    # One entry per open collection: [anchor, expanded node count so far].
    stack: list[list[Any]] = [[None, 0]]
    sizes: dict[str, int] = {}
    aliases = 0

    def add(size: int, event: Any) -> None:
        stack[-1][1] += size
        if stack[-1][1] > MAX_YAML_NODES:
            raise InputError(f"{source}: expands to more than {MAX_YAML_NODES} values (aliases)"
                             f"{_at(event)}")

    for event in yaml.parse(text, Loader=SafeLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            if len(stack) > MAX_YAML_DEPTH:
                raise InputError(f"{source}: nested deeper than {MAX_YAML_DEPTH} levels"
                                 f"{_at(event)}")
            stack.append([event.anchor, 1])
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            anchor, size = stack.pop()
            if anchor is not None:
                sizes[anchor] = size
            add(size, event)
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_YAML_ALIASES:
                raise InputError(f"{source}: more than {MAX_YAML_ALIASES} aliases (*name)"
                                 f"{_at(event)}")
            add(sizes.get(event.anchor or "", 1), event)
        elif isinstance(event, yaml.ScalarEvent):
            if len(event.value) > MAX_YAML_SCALAR:
                raise InputError(f"{source}: a value longer than {MAX_YAML_SCALAR} characters"
                                 f"{_at(event)}")
            if event.anchor is not None:
                sizes[event.anchor] = 1
            add(1, event)


def load_yaml(text: str, source: str) -> Any:
    """``yaml.safe_load`` within the limits of :func:`check_yaml`, libyaml when present.

    Raises:
        InputError: a limit is passed.
        yaml.YAMLError: the text is not YAML.
    """
    check_yaml(text, source)
    try:
        return yaml.load(text, Loader=SafeLoader)
    except (ValueError, OverflowError, RecursionError) as exc:  # e.g. a 5000-digit integer
        raise InputError(f"{source}: a value cannot be read: {clip(str(exc))}") from None


def _at(event: Any) -> str:
    mark = getattr(event, "start_mark", None)
    return f" at line {mark.line + 1}" if mark is not None else ""


def _size(n: int) -> str:
    if n >= 1_000_000:
        return f"{n / 1_000_000:g} MB"
    return f"{n / 1000:g} KB" if n >= 1000 and n % 1000 == 0 else f"{n} bytes"
