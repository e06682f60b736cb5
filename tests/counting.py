"""Counted work, for tests that must not time things (timings belong in benchmarks/)."""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable
from types import FrameType


def python_lines_executed(fn: Callable[[], object]) -> int:
    """How many Python lines ``fn()`` executes (a C call such as bisect counts as one line).

    The garbage collector is run before and held off during the call: a collection
    that falls inside it runs the finalizers (``__del__``, weakref callbacks) of
    whatever earlier tests left behind, and their lines would be counted as ``fn``'s,
    so the same call counted more in a full-suite run than alone.
    """
    count = 0

    def tracer(frame: FrameType, event: str, arg: object) -> object:
        nonlocal count
        if event == "line":
            count += 1
        return tracer

    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    sys.settrace(tracer)
    try:
        fn()
    finally:
        sys.settrace(None)
        if was_enabled:
            gc.enable()
    return count
