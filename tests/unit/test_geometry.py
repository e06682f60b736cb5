"""The value types of neurotrack.geometry: frozen, compared by value."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from neurotrack.geometry import STOP, Command


def test_a_command_is_built_positionally_or_by_keyword_and_compares_by_value() -> None:
    # Command has a hand-written fast __init__ (see geometry.py): it must behave as the
    # dataclass one would.
    assert Command(1.0, -0.5) == Command(v=1.0, w=-0.5) == Command(1.0, w=-0.5)
    assert Command(1.0, -0.5) != Command(1.0, 0.5)
    assert hash(Command(0.0, 0.0)) == hash(STOP)
    assert repr(Command(1.0, 2.0)) == "Command(v=1.0, w=2.0)"
    assert dataclasses.replace(Command(1.0, 2.0), w=3.0) == Command(1.0, 3.0)
    assert pickle.loads(pickle.dumps(Command(1.5, 2.5))) == Command(1.5, 2.5)


def test_a_command_stays_frozen() -> None:
    cmd = Command(1.0, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cmd.v = 3.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        Command(1.0)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        Command(1.0, 2.0, 3.0)  # type: ignore[call-arg]
