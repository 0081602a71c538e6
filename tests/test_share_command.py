"""The swarm command codec."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.share.command import (
    SIZE,
    CommandDecodeError,
    SwarmCommand,
    decode_command,
    encode_command,
    parse_target,
)

metres = st.floats(-1e6, 1e6, allow_nan=False)


@settings(deadline=None)
@given(kind=st.sampled_from(["start", "hold", "land", "goto"]), x=metres, y=metres,
       seq=st.integers(0, 2**32 - 1), t=st.floats(0.0, 4e9))
def test_round_trip(kind, x, y, seq, t):
    cmd = SwarmCommand(kind, (x, y) if kind == "goto" else None, seq, t)
    payload = encode_command(cmd)
    assert len(payload) == SIZE == 32
    assert decode_command(payload) == cmd


def _reason(payload: bytes) -> str:
    with pytest.raises(CommandDecodeError) as info:
        decode_command(payload)
    return info.value.reason


def test_rejects():
    good = encode_command(SwarmCommand("goto", (40.0, 40.0), 3, 1.8e9))
    assert _reason(good[:-1]) == "length"
    assert _reason(b"") == "length"
    assert _reason(b"\x02" + good[1:]) == "version"
    assert _reason(good[:1] + b"\x09" + good[2:]) == "kind"
    assert _reason(good[:1] + b"\x00" + good[2:]) == "kind"
    nan_target = bytearray(good)
    struct.pack_into("<d", nan_target, 16, math.nan)
    assert _reason(bytes(nan_target)) == "value"
    far = bytearray(good)
    struct.pack_into("<d", far, 24, 1e7)
    assert _reason(bytes(far)) == "value"
    bad_time = bytearray(good)
    struct.pack_into("<d", bad_time, 8, math.inf)
    assert _reason(bytes(bad_time)) == "value"


@pytest.mark.parametrize(("kind", "target"), [
    ("fly", None), ("goto", None), ("start", (1.0, 2.0)), ("goto", (math.nan, 0.0)),
])
def test_constructor_refuses_nonsense(kind, target):
    with pytest.raises(ValueError):
        SwarmCommand(kind, target, 1, 1.8e9)


def test_parse_target():
    assert parse_target("40,-12.5") == (40.0, -12.5)
    for bad in ("40", "40,40,1", "a,b", "nan,1", "inf,0", ""):
        with pytest.raises(ValueError, match="X,Y"):
            parse_target(bad)
