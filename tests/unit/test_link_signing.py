"""One signing-key file rule for the daemon, its tools and the simulator (neurotrack.link)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from neurotrack.link.signing import (
    MAX_KEY_FILE_BYTES,
    SigningKeyError,
    decode_signing_key,
    read_signing_key,
)

KEY = bytes(range(32))


@pytest.mark.parametrize(
    "content",
    [KEY.hex().encode(), KEY.hex().upper().encode() + b"\n", b"  " + KEY.hex().encode() + b"\r\n",
     KEY],
    ids=["hex", "hex_upper_newline", "hex_surrounded_by_whitespace", "raw"],
)
def test_a_key_file_is_64_hex_digits_or_exactly_32_raw_bytes(tmp_path: Path,
                                                              content: bytes) -> None:
    path = tmp_path / "key"
    path.write_bytes(content)
    assert read_signing_key(path) == KEY


def test_raw_bytes_that_start_or_end_with_whitespace_bytes_stay_as_they_are() -> None:
    raw = b"\n" + bytes(range(100, 130)) + b" "
    assert len(raw) == 32
    assert decode_signing_key(raw) == raw


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"abcd", "holds 4 hex digits; a signing key is 64 hex digits"),
        (KEY.hex().encode()[:-2], "holds 62 hex digits"),
        (KEY.hex().encode()[:32], "holds 32 hex digits"),  # 32 bytes, but a short hex key
        (b"\x00" * 31, "holds 31 bytes, neither 64 hex digits nor exactly 32 raw bytes"),
        (b"\x00" * 33, "holds 33 bytes, neither"),
        (b"", "holds 0 bytes, neither"),
        (" ".join(KEY.hex()[i:i + 2] for i in range(0, 64, 2)).encode(), "holds 95 bytes"),
    ],
    ids=["short_hex", "hex_62", "hex_32_is_not_raw", "raw_31", "raw_33", "empty", "spaced_hex"],
)
def test_a_bad_key_file_is_refused_naming_the_file_and_the_problem(
    tmp_path: Path, content: bytes, message: str
) -> None:
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(SigningKeyError, match=message) as info:
        read_signing_key(path)
    assert str(info.value).startswith(f"{path}: ")


def test_a_missing_key_file_is_a_signing_key_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyError, match=r"missing\.key: cannot read signing key: No such"):
        read_signing_key(tmp_path / "missing.key")


def test_a_key_file_over_the_cap_is_refused_with_the_cap_stated(tmp_path: Path) -> None:
    path = tmp_path / "big.key"
    path.write_bytes(KEY.hex().encode() + b" " * MAX_KEY_FILE_BYTES)
    with pytest.raises(SigningKeyError, match="larger than 1024 bytes"):
        read_signing_key(path)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_dev_zero_is_refused_after_reading_at_most_the_cap() -> None:
    # An unbounded read would never return; a bounded one refuses at once.
    with pytest.raises(SigningKeyError, match="/dev/zero: larger than 1024 bytes"):
        read_signing_key("/dev/zero")


def test_a_signing_key_error_is_a_value_error_so_cli_front_ends_exit_2() -> None:
    assert issubclass(SigningKeyError, ValueError)
