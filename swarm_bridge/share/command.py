"""Swarm commands on ``PREFIX/<swarm>/command`` (issue 4, item 3): start, hold, land, goto.

Wire format (version 1), little-endian, 32 bytes::

    offset size  field
    0      1     version (uint8) = 1
    1      1     kind (uint8): 1 start, 2 hold, 3 land, 4 goto
    2      2     reserved, 0
    4      4     seq (uint32), chosen by the sender
    8      8     time (float64), s, UNIX epoch when the command was issued
    16     16    target x, y (2 x float64), m, swarm ENU frame; NaN unless goto

A sender may publish the same bytes several times (a late or lossy subscriber still gets
one); receivers de-duplicate identical payloads.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

VERSION = 1
_STRUCT = struct.Struct("<BBHId2d")
SIZE = _STRUCT.size
KINDS: tuple[str, ...] = ("start", "hold", "land", "goto")
_CODE = {name: i + 1 for i, name in enumerate(KINDS)}
_NAME = {code: name for name, code in _CODE.items()}
MAX_TARGET = 1.0e6
"""m: a goto target component beyond this is refused."""


class CommandDecodeError(ValueError):
    """A command payload was refused; :attr:`reason` says why."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"swarm command rejected ({reason}): {detail}")


@dataclass(frozen=True)
class SwarmCommand:
    """A command to the whole swarm.

    Attributes
    ----------
    kind: "start" (begin flocking), "hold" (stop and hover), "land", or "goto".
    target: (x, y), m, swarm ENU frame, the navigation destination for "goto"; else ``None``.
    seq: sender's sequence number, uint32.
    time: s, UNIX epoch when the command was issued.
    """

    kind: str
    target: tuple[float, float] | None
    seq: int
    time: float

    def __post_init__(self) -> None:
        if self.kind not in _CODE:
            raise ValueError(f"command kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if (self.kind == "goto") != (self.target is not None):
            raise ValueError("goto needs a target (x, y); the other commands take none")
        if self.target is not None and (
            len(self.target) != 2
            or not all(math.isfinite(v) and abs(v) <= MAX_TARGET for v in self.target)
        ):
            raise ValueError(f"goto target must be two finite ENU metres, got {self.target!r}")
        if not 0 <= self.seq <= 0xFFFFFFFF:
            raise ValueError(f"seq must be a uint32, got {self.seq}")
        if not math.isfinite(self.time):
            raise ValueError(f"time must be finite, got {self.time}")


def encode_command(cmd: SwarmCommand) -> bytes:
    """The 32-byte wire form of ``cmd``."""
    x, y = cmd.target if cmd.target is not None else (math.nan, math.nan)
    return _STRUCT.pack(VERSION, _CODE[cmd.kind], 0, cmd.seq, cmd.time, x, y)


def decode_command(payload: bytes) -> SwarmCommand:
    """Decode and check a command payload.

    Raises
    ------
    CommandDecodeError
        ``reason`` "length", "version", "kind", or "value" (bad target or time).
    """
    if len(payload) != SIZE:
        raise CommandDecodeError("length", f"{len(payload)} bytes, expected {SIZE}")
    version, code, _, seq, stamp, x, y = _STRUCT.unpack(payload)
    if version != VERSION:
        raise CommandDecodeError("version", f"version {version}, expected {VERSION}")
    if code not in _NAME:
        raise CommandDecodeError("kind", f"kind code {code}")
    kind = _NAME[code]
    target = (x, y) if kind == "goto" else None
    try:
        return SwarmCommand(kind=kind, target=target, seq=seq, time=stamp)
    except ValueError as exc:
        raise CommandDecodeError("value", str(exc)) from None


def parse_target(text: str) -> tuple[float, float]:
    """``"X,Y"`` (ENU metres) as a tuple; raises ValueError with a readable message."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected X,Y in ENU metres (e.g. 40,40), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and max(abs(x), abs(y)) <= MAX_TARGET):
        raise ValueError(f"expected finite X,Y within {MAX_TARGET:g} m, got {text!r}")
    return x, y
