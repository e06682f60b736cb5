"""Input limits (issue 10, finding 8): every file is read within its cap, YAML is
parsed within depth, alias and length limits, and values in messages are cut.

Files here are temporary files and /dev/zero (read through the real readers)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from neurotrack.service.config import ConfigError, load_config
from neurotrack.service.mission.files import WaypointFileError, parse_text, read_waypoint_file

from neurotrack.link.inputs import (
    CONFIG_FILE_BYTES,
    MAX_YAML_ALIASES,
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    InputError,
    SafeLoader,
    clip,
    load_yaml,
    read_bounded,
)
from neurotrack.link.urls import parse_link_url

DEV_ZERO = Path("/dev/zero")
LAUGHS = "\n".join(
    [f"a0: &a0 [{', '.join(['lol'] * 9)}]"]
    + [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 9)}]" for k in range(1, 10)]
) + "\n"


def test_libyaml_is_used_where_pyyaml_has_it() -> None:
    assert SafeLoader is getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def test_dev_zero_is_refused_at_the_cap_naming_it() -> None:
    with pytest.raises(InputError, match=r"larger than 1 MB"):
        read_bounded(DEV_ZERO, CONFIG_FILE_BYTES, "config file")


@pytest.mark.parametrize("cap", [0, 1, 1024])
def test_a_file_exactly_at_the_cap_is_read(tmp_path: Path, cap: int) -> None:
    path = tmp_path / "f"
    path.write_bytes(b"x" * cap)
    assert read_bounded(path, cap, "file") == b"x" * cap
    path.write_bytes(b"x" * (cap + 1))
    with pytest.raises(InputError, match="larger than"):
        read_bounded(path, cap, "file")


def test_yaml_nested_past_the_limit_is_refused_without_recursion() -> None:
    text = "a: " + "[" * (MAX_YAML_DEPTH + 1) + "]" * (MAX_YAML_DEPTH + 1)
    with pytest.raises(InputError, match=f"deeper than {MAX_YAML_DEPTH}"):
        load_yaml(text, "t.yaml")
    ok = MAX_YAML_DEPTH - 1  # plus the mapping
    assert load_yaml("a: " + "[" * ok + "]" * ok, "t") is not None


def test_the_billion_laughs_is_refused_by_its_expansion_before_anything_is_built() -> None:
    # Refused by the streaming pass over the parse events: nothing is constructed.
    with pytest.raises(InputError, match=f"more than {MAX_YAML_NODES} values"):
        load_yaml(LAUGHS, "laughs.yaml")


def test_many_aliases_are_refused_even_if_small() -> None:
    text = "a: &a 1\nb: [" + ", ".join(["*a"] * (MAX_YAML_ALIASES + 1)) + "]\n"
    with pytest.raises(InputError, match=f"more than {MAX_YAML_ALIASES} aliases"):
        load_yaml(text, "t.yaml")


def test_a_5000_digit_integer_is_an_input_error_not_a_value_error_escaping() -> None:
    with pytest.raises(InputError, match="cannot be read"):
        load_yaml("a: " + "9" * 5000, "t.yaml")


def test_clip_is_bounded_for_huge_deep_and_self_referencing_values() -> None:
    deep: list[object] = []
    deep.append(deep)
    for value in ("x" * 10**6, 10**400, 10**5000, deep, {"k": ["v"] * 10**5}):
        assert len(clip(value)) <= 80


@pytest.mark.parametrize(("text", "match"), [
    ("loop:\n  rate_hz: " + "9" * 400 + "\n", "must be a finite number"),
    ("loop:\n  rate_hz: " + "9" * 5000 + "\n", "cannot be read"),
    ("link:\n  system_id: " + "9" * 400 + "\n", "must be <= 255"),  # found by the fuzzer
    ("loop: " + "[" * 3000 + "]" * 3000 + "\n", "nest"),
    (LAUGHS, "values"),
    ("a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
     "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nloop:\n  rate_hz: *c\n", "must be a number"),
])
def test_hostile_config_is_one_config_error_with_a_short_message(
        tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "neurotrack.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_config(path)
    assert max(len(line) for line in str(err.value).splitlines()[1:]) < 200


def test_dev_zero_and_binary_as_config_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="larger than 1 MB"):
        load_config(DEV_ZERO)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError, match="not a text config file"):
        load_config(binary)


@pytest.mark.parametrize(("text", "match"), [
    ("frame: local\nwaypoints: " + "[" * 3000 + "]" * 3000, "nest"),  # libyaml's own limit
    ("frame: local\nwaypoints:\n  - {x: " + "9" * 5000 + ", y: 1}\n", "bad value"),
    ("frame: local\n" + LAUGHS + "waypoints: []\n", "values"),
])
def test_hostile_yaml_mission_files_are_refused_with_a_message(text: str, match: str) -> None:
    with pytest.raises(WaypointFileError, match=match):
        parse_text(text, "yaml", "m.yaml")


@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000, '{"a": ' + "9" * 5000 + "}"])
def test_hostile_json_plan_files_are_refused_with_a_message(text: str) -> None:
    with pytest.raises(WaypointFileError, match="bad JSON"):
        parse_text(text, "plan", "m.plan")


def test_dev_zero_as_a_mission_file_is_refused_at_10_mb() -> None:
    with pytest.raises(WaypointFileError, match="larger than 10 MB"):
        read_waypoint_file(DEV_ZERO, "wpl")


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:\uff11\uff12\uff13", "udpin:[::1:1",
                                 "udpin:127.0.0.1:\u0661\u0662", "udpout:127.0.0.1:+80"])
def test_urls_with_non_ascii_digits_or_broken_brackets_are_refused(url: str) -> None:
    with pytest.raises(ValueError, match=r"not allowed|not supported|must be a number|port"):
        parse_link_url(url)
