"""The state decoder against the straightforward one it replaced (kept here as the oracle):
the same record, or the same rejection reason, for valid and garbage payloads alike."""

from __future__ import annotations

import math
import struct
import time

from hypothesis import event, given, settings
from hypothesis import strategies as st

from swarm_bridge.share import codec
from swarm_bridge.share.codec import (
    MAX_FUTURE,
    MAX_POSITION,
    MAX_SPEED,
    MIN_TIME,
    SIZE,
    VERSION,
    Flavour,
    StateDecodeError,
    StateRecord,
    StatusFlags,
    decode_state,
    encode_state,
)

NOW = 1.8e9
_LAYOUT = struct.Struct("<BBBHId3d3d8s")
_FLAGS = {v: StatusFlags(v) for v in range(64)}


def reference_decode(payload: bytes, key_sysid: int | None, now: float) -> StateRecord:
    """The decoder as it was before the fast one (max/abs checks, no mode cache)."""
    if len(payload) != SIZE:
        raise StateDecodeError("length", "")
    if payload[0] != VERSION:
        raise StateDecodeError("version", "")
    (_, sysid, flavour, flags, seq, stamp, px, py, pz, vx, vy, vz,
     raw_mode) = _LAYOUT.unpack(payload)
    if sysid == 0 or (key_sysid is not None and sysid != key_sysid):
        raise StateDecodeError("sysid", "")
    if not all(math.isfinite(v) for v in (stamp, px, py, pz, vx, vy, vz)):
        raise StateDecodeError("non_finite", "")
    if max(abs(px), abs(py), abs(pz)) > MAX_POSITION:
        raise StateDecodeError("implausible", "")
    if max(abs(vx), abs(vy), abs(vz)) > MAX_SPEED:
        raise StateDecodeError("implausible", "")
    if stamp < MIN_TIME or stamp > now + MAX_FUTURE:
        raise StateDecodeError("implausible", "")
    if flavour not in (0, 1, 2) or flags not in _FLAGS:
        raise StateDecodeError("implausible", "")
    mode = raw_mode.rstrip(b"\0")
    try:
        text = mode.decode("ascii")
    except UnicodeDecodeError:
        text = ""
    if len(text) != len(mode) or not text.isprintable():
        raise StateDecodeError("mode", "")
    return StateRecord(sysid, seq, stamp, (px, py, pz), (vx, vy, vz), _FLAGS[flags],
                       Flavour(flavour), text)


def outcome(decode, payload: bytes, key_sysid: int | None) -> object:
    try:
        return decode(payload, key_sysid, now=NOW) if decode is decode_state \
            else decode(payload, key_sysid, NOW)
    except StateDecodeError as exc:
        return exc.reason


edge = st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1.0e308, -1.0e308,
                        MAX_POSITION, -MAX_POSITION, math.nextafter(MAX_POSITION, math.inf),
                        MAX_SPEED, -MAX_SPEED, math.nextafter(-MAX_SPEED, -math.inf),
                        MIN_TIME, NOW + MAX_FUTURE, math.nextafter(NOW + MAX_FUTURE, math.inf)])


def mostly(valid: st.SearchStrategy, odd: st.SearchStrategy) -> st.SearchStrategy:
    """``valid`` values nine times in ten, else ``odd`` ones."""
    return st.integers(0, 9).flatmap(lambda k: odd if k == 0 else valid)


value = mostly(st.floats(-150.0, 150.0), st.one_of(st.floats(-1.0e7, 1.0e7), edge))
raw_mode = mostly(st.sampled_from([b"GUIDED\0\0", b"OFFBOARD", b"\0" * 8, b"LOITER\0\0"]),
                  st.one_of(st.binary(min_size=8, max_size=8),
                            st.sampled_from([b"GUI\0DED\0", b"GUIDED\x7f\0", b"AUTO \0\0\0"])))


@settings(deadline=None, max_examples=1500)
@given(version=mostly(st.just(VERSION), st.integers(0, 255)), sysid=st.integers(0, 255),
       flavour=mostly(st.integers(0, 2), st.integers(0, 255)),
       flags=mostly(st.integers(0, 63), st.integers(0, 0xFFFF)), seq=st.integers(0, 2**32 - 1),
       stamp=mostly(st.floats(NOW - 10.0, NOW + 4.0), st.one_of(st.floats(0.0, 2.0e9), edge)),
       position=st.tuples(value, value, value), velocity=st.tuples(value, value, value),
       mode=raw_mode, key=mostly(st.just(-1), st.one_of(st.none(), st.integers(0, 255))))
def test_fields_decode_as_the_reference_decodes_them(version, sysid, flavour, flags, seq, stamp,
                                                     position, velocity, mode, key) -> None:
    payload = _LAYOUT.pack(version, sysid, flavour, flags, seq, stamp, *position, *velocity,
                           mode)
    key = sysid if key == -1 else key  # -1: the key's sysid is the record's
    got = outcome(decode_state, payload, key)
    assert got == outcome(reference_decode, payload, key)
    event("accepted" if isinstance(got, StateRecord) else f"rejected: {got}")


@settings(deadline=None, max_examples=500)
@given(payload=st.binary(max_size=80), flips=st.lists(st.tuples(st.integers(0, SIZE - 1),
                                                                 st.integers(0, 255)),
                                                       max_size=6))
def test_garbage_is_rejected_for_the_same_reason(payload, flips) -> None:
    good = bytearray(encode_state(StateRecord(7, 3, NOW, (1.0, 2.0, 3.0), (0.0, 0.5, 0.0),
                                              StatusFlags.ARMED, Flavour.PX4, "OFFBOARD")))
    for offset, byte in flips:
        good[offset] = byte
    for candidate in (payload, bytes(good)):
        for key in (None, 7):
            assert outcome(decode_state, candidate, key) == outcome(reference_decode, candidate,
                                                                   key)


def test_many_modes_are_decoded_and_only_a_few_remembered() -> None:
    now = time.time()
    for k in range(3 * codec._MODES_HELD):
        name = f"M{k}"
        rec = StateRecord(1, k, now, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), StatusFlags(0),
                          Flavour.ARDUPILOT, name)
        assert decode_state(encode_state(rec), 1).mode == name
        assert len(codec._MODES) <= codec._MODES_HELD
