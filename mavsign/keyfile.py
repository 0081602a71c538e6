"""MAVLink 2 signing key files: the 32-byte secret as 64 hexadecimal characters on one line
(the format ``vehicle-sim --signing-key`` and ``swarm-bridge agent --signing-key`` read)."""

from __future__ import annotations

import os
import secrets
from pathlib import Path

KEY_BYTES = 32


class KeyFileError(ValueError):
    """A signing key file is missing or malformed; the message names the file."""


def new_key() -> bytes:
    """A fresh random 32-byte signing key."""
    return secrets.token_bytes(KEY_BYTES)


def read_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in ``path``.

    Raises
    ------
    KeyFileError
        If the file cannot be read or is not exactly 64 hex characters (surrounding
        whitespace allowed).
    """
    try:
        text = Path(path).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"cannot read signing key file {path}: {exc}") from None
    if len(text) != 2 * KEY_BYTES:
        raise KeyFileError(f"signing key file {path}: expected {2 * KEY_BYTES} hex characters "
                           f"on one line, got {len(text)} characters")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f"signing key file {path}: not hexadecimal") from None


def write_key(path: str | os.PathLike[str], key: bytes) -> None:
    """Write ``key`` (32 bytes) to ``path`` as 64 hex characters and a newline, mode 0600."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(key.hex() + "\n")
