"""The state record codec: round trip and every reject path."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from share_util import record

from swarm_bridge.share.codec import (
    MIN_TIME,
    SIZE,
    Flavour,
    StateDecodeError,
    StateRecord,
    StatusFlags,
    decode_state,
    encode_state,
)

NOW = 1.8e9
coord = st.floats(-1e6, 1e6, allow_nan=False)
speed = st.floats(-200.0, 200.0, allow_nan=False)
mode = st.text(alphabet=st.characters(min_codepoint=0x21, max_codepoint=0x7E), max_size=8)


@settings(deadline=None)
@given(
    sysid=st.integers(1, 255), seq=st.integers(0, 2**32 - 1),
    t=st.floats(MIN_TIME, NOW + 5.0), position=st.tuples(coord, coord, coord),
    velocity=st.tuples(speed, speed, speed), flags=st.integers(0, 63),
    flavour=st.sampled_from(list(Flavour)), mode=mode,
)
def test_round_trip(sysid, seq, t, position, velocity, flags, flavour, mode):
    rec = StateRecord(sysid, seq, t, position, velocity, StatusFlags(flags), flavour, mode)
    payload = encode_state(rec)
    assert len(payload) == SIZE == 73
    assert payload[0] == 1
    assert decode_state(payload, sysid, now=NOW) == rec
    assert decode_state(payload, None, now=NOW) == rec


def test_little_endian_layout():
    payload = encode_state(record(sysid=9, seq=0x01020304, mode="LOITER"))
    assert payload[1] == 9
    assert payload[5:9] == bytes([4, 3, 2, 1])
    assert payload[65:73] == b"LOITER\0\0"


def _reason(payload: bytes, key_sysid: int | None = 7, now: float | None = None) -> str:
    with pytest.raises(StateDecodeError) as info:
        decode_state(payload, key_sysid, now=now)
    assert str(info.value).startswith(f"state record rejected ({info.value.reason})")
    return info.value.reason


def _patch(payload: bytes, fmt: str, offset: int, *values: object) -> bytes:
    buf = bytearray(payload)
    struct.pack_into(fmt, buf, offset, *values)
    return bytes(buf)


def test_rejects_length():
    good = encode_state(record())
    for bad in (b"", good[:-1], good + b"\0", b"\x01" * 200):
        assert _reason(bad) == "length"


def test_rejects_version():
    good = encode_state(record())
    for version in (0, 2, 255):
        assert _reason(bytes([version]) + good[1:]) == "version"


def test_rejects_sysid_mismatch_and_zero():
    good = encode_state(record(sysid=7))
    assert _reason(good, key_sysid=8) == "sysid"
    assert _reason(_patch(good, "<B", 1, 0), key_sysid=None) == "sysid"


@pytest.mark.parametrize("offset", [9, 17, 25, 33, 41, 49, 57])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_rejects_non_finite(offset, value):
    assert _reason(_patch(encode_state(record()), "<d", offset, value)) == "non_finite"


@pytest.mark.parametrize(("fmt", "offset", "value"), [
    ("<d", 17, 1.0e6 + 1.0),        # x beyond 1000 km
    ("<d", 33, -2.0e6),              # z
    ("<d", 41, 200.5),               # vx beyond 200 m/s
    ("<d", 57, -1e3),                # vz
    ("<B", 2, 9),                    # unknown flavour
    ("<H", 3, 64),                   # unknown flag bit
])
def test_rejects_implausible_values(fmt, offset, value):
    assert _reason(_patch(encode_state(record()), fmt, offset, value)) == "implausible"


def test_rejects_implausible_times():
    now = 1.8e9
    assert _reason(encode_state(record(t=now + 5.5)), now=now) == "implausible"
    assert _reason(encode_state(record(t=MIN_TIME - 1.0)), now=now) == "implausible"
    assert decode_state(encode_state(record(t=now + 4.5)), 7, now=now).time == now + 4.5


def test_rejects_bad_mode_bytes():
    good = encode_state(record())
    assert _reason(_patch(good, "8s", 65, b"GUI\0DED\0")) == "mode"
    assert _reason(_patch(good, "8s", 65, b"\xffGUIDED\0")) == "mode"
    assert _reason(_patch(good, "8s", 65, b"GUI\nDED\0")) == "mode"


@pytest.mark.parametrize("kw", [
    {"sysid": 0}, {"sysid": 256}, {"seq": -1}, {"seq": 2**32}, {"mode": "OFFBOARD1"},
    {"mode": "GÜIDED"}, {"mode": "A\tB"}, {"position": (1.0, 2.0)},
])
def test_encode_refuses_unrepresentable(kw):
    with pytest.raises(ValueError):
        encode_state(record(**kw))


def test_decode_error_is_value_error():
    assert issubclass(StateDecodeError, ValueError)


def test_huge_finite_values_are_implausible_not_non_finite():
    payload = _patch(_patch(encode_state(record()), "<d", 17, 1e308), "<d", 25, 1e308)
    assert _reason(payload) == "implausible"
