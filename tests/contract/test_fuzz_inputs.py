"""The fuzz suite, short and bounded: every entry point a stranger's input reaches
(tests/fuzz/targets.py) takes Hypothesis' inputs without an unhandled exception
and without a handler fault the link had to contain. The long run (100 000 inputs
per entry point, with the loop rate measured) is benchmarks/bench_fuzz.py."""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz.targets import TARGETS, Target

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module", params=sorted(TARGETS))
def target(request: pytest.FixtureRequest) -> Iterator[Target]:
    made = TARGETS[request.param]()
    yield made
    made.close()


def check(target: Target, value: object) -> None:
    target.run(value)  # refused or accepted: either is fine; raising is the bug
    assert target.faults() == 0, f"{target.name}: a handler raised on {value!r:.200}"


@SETTINGS
@given(rng=st.randoms(use_true_random=False))
def test_generated_inputs_never_raise(target: Target, rng: random.Random) -> None:
    # Structure-aware inputs (valid frames with hostile fields, near-valid files),
    # drawn from the target's own generator with Hypothesis' seed.
    check(target, target.generate(rng))


@SETTINGS
@given(data=st.binary(max_size=600))
def test_raw_bytes_never_raise_on_the_mavlink_links(data: bytes) -> None:
    for name in ("mavlink-autopilot", "mavlink-gcs", "mission-server"):
        target = _shared(name)
        check(target, data)


@SETTINGS
@given(text=st.text(max_size=400))
def test_raw_text_never_raises_in_the_parsers(text: str) -> None:
    check(_shared("url"), text)
    for fmt in ("wpl", "yaml", "csv", "plan"):
        check(_shared("waypoint-files"), (fmt, text))
    check(_shared("config"), text)


_MADE: dict[str, Target] = {}


def _shared(name: str) -> Target:
    if name not in _MADE:
        _MADE[name] = TARGETS[name]()
    return _MADE[name]


def teardown_module() -> None:
    for made in _MADE.values():
        made.close()
