"""MAVLink 2 signing key files: one rule for the daemon, its tools and the simulator.

A key file holds the 32-byte secret either as 64 hex digits (surrounding
whitespace, such as the newline of ``openssl rand -hex 32 > key``, is ignored) or
as exactly the 32 raw bytes. Anything else is refused with a message that names
the file and what is wrong with it; in particular a file of hex digits that are
not 64 (a 128-bit key, a truncated copy) is never taken for raw bytes.

A key file is small, so at most :data:`MAX_KEY_FILE_BYTES` + 1 bytes are read:
``/dev/zero`` or a log file given by mistake is refused at once instead of being
read until memory runs out.
"""

from __future__ import annotations

import string
from pathlib import Path

SIGNING_KEY_BYTES = 32  # MAVLink 2 signing: a 32-byte secret key
MAX_KEY_FILE_BYTES = 1024  # 1 KB: a key file is 32 or 64-odd bytes
_HEX_DIGITS = frozenset(string.hexdigits.encode("ascii"))


class SigningKeyError(ValueError):
    """A signing key file cannot be read or does not hold a key; the message names the file."""


def decode_signing_key(raw: bytes, source: str = "signing key") -> bytes:
    """The 32-byte key a key file's contents hold.

    Args:
        raw: the file's bytes.
        source: how to name the file in an error (its path).

    Raises:
        SigningKeyError: neither 64 hex digits nor exactly 32 raw bytes.
    """
    text = raw.strip()
    if text and all(byte in _HEX_DIGITS for byte in text):
        if len(text) == 2 * SIGNING_KEY_BYTES:
            return bytes.fromhex(text.decode("ascii"))
        raise SigningKeyError(
            f"{source}: holds {len(text)} hex digits; a signing key is 64 hex digits "
            "(or exactly 32 raw bytes)"
        )
    if len(raw) == SIGNING_KEY_BYTES:
        return bytes(raw)
    raise SigningKeyError(
        f"{source}: holds {len(raw)} bytes, neither 64 hex digits nor exactly 32 raw "
        "bytes (the two forms of a signing key file)"
    )


def read_signing_key(path: str | Path) -> bytes:
    """Read and decode a signing key file (see the module docstring).

    Raises:
        SigningKeyError: the file cannot be opened or read, is larger than
            1 KB, or does not hold a key; the message names the file.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise SigningKeyError(f"{path}: cannot read signing key: {exc.strerror or exc}") from exc
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise SigningKeyError(
            f"{path}: larger than {MAX_KEY_FILE_BYTES} bytes (the cap for a key file); "
            "a signing key is 64 hex digits or exactly 32 raw bytes"
        )
    return decode_signing_key(raw, str(path))
