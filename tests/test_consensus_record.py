"""The agreed-centroid record (the optional attachment of a state): round trip and every
refusal."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm_bridge.share.codec import (
    CENTROID_REASONS,
    CENTROID_SIZE,
    MAX_DEGREE,
    MAX_OFFSET,
    CentroidDecodeError,
    CentroidRecord,
    decode_centroid,
    encode_centroid,
)

component = st.floats(-MAX_OFFSET / 2.0, MAX_OFFSET / 2.0, allow_nan=False)
seqs = st.integers(0, 2**32 - 1)
degrees = st.floats(0.0, MAX_DEGREE, allow_nan=False)
finite = st.floats(allow_nan=False, allow_infinity=False)


def _reason(attachment: bytes, seq: int) -> str:
    with pytest.raises(CentroidDecodeError) as info:
        decode_centroid(attachment, seq)
    assert str(info.value).startswith(f"centroid record rejected ({info.value.reason})")
    assert info.value.reason in CENTROID_REASONS
    return info.value.reason


def _raw(version: int, seq: int, x: float, y: float, z: float, degree: float) -> bytes:
    return struct.pack("<BI3dd", version, seq, x, y, z, degree)


@settings(deadline=None)
@given(seq=seqs, offset=st.tuples(component, component, component), degree=degrees)
def test_round_trip(seq, offset, degree):
    rec = CentroidRecord(seq, offset, degree)
    attachment = encode_centroid(rec)
    assert len(attachment) == CENTROID_SIZE == 37
    assert decode_centroid(attachment, seq) == rec


def test_little_endian_layout():
    attachment = encode_centroid(CentroidRecord(0x01020304, (1.0, -2.0, 0.0), 3.5))
    assert attachment[0] == 1
    assert attachment[1:5] == bytes([4, 3, 2, 1])
    assert struct.unpack("<3dd", attachment[5:]) == (1.0, -2.0, 0.0, 3.5)


@given(data=st.binary(max_size=80).filter(lambda b: len(b) != CENTROID_SIZE), seq=seqs)
def test_refuses_any_other_length(data, seq):
    assert _reason(data, seq) == "length"


@given(version=st.integers(0, 255).filter(lambda v: v != 1), seq=seqs)
def test_refuses_other_versions(version, seq):
    assert _reason(_raw(version, seq, 0.0, 0.0, 0.0, 1.0), seq) == "version"


@given(seq=seqs, other=seqs)
def test_refuses_a_record_of_another_state(seq, other):
    assume(seq != other)
    assert _reason(encode_centroid(CentroidRecord(other, (1.0, 2.0, 3.0), 1.0)), seq) == "seq"


@given(slot=st.integers(0, 3), value=st.sampled_from([math.nan, math.inf, -math.inf]),
       seq=seqs)
def test_refuses_non_finite_values(slot, value, seq):
    values = [1.0, 2.0, 3.0, 4.0]
    values[slot] = value
    assert _reason(_raw(1, seq, *values), seq) == "non_finite"


@given(x=finite, y=finite, z=finite, seq=seqs)
def test_refuses_offsets_beyond_the_bound(x, y, z, seq):
    """|z| > 1e6 m (huge finite values whose sum overflows included) is implausible."""
    if math.hypot(x, y, z) <= MAX_OFFSET:
        assert decode_centroid(_raw(1, seq, x, y, z, 1.0), seq).offset == (x, y, z)
    else:
        assert _reason(_raw(1, seq, x, y, z, 1.0), seq) == "implausible"


@given(degree=finite.filter(lambda d: not 0.0 <= d <= MAX_DEGREE), seq=seqs)
def test_refuses_degrees_outside_their_range(degree, seq):
    assert _reason(_raw(1, seq, 0.0, 0.0, 0.0, degree), seq) == "implausible"


@pytest.mark.parametrize("kw", [
    {"seq": -1}, {"seq": 2**32}, {"offset": (1.0, 2.0)}, {"offset": (math.nan, 0.0, 0.0)},
    {"offset": (2e6, 0.0, 0.0)}, {"degree": -0.5}, {"degree": math.inf},
    {"degree": MAX_DEGREE + 1.0},
])
def test_encode_refuses_what_decode_would(kw):
    values = {"seq": 1, "offset": (0.0, 0.0, 0.0), "degree": 1.0, **kw}
    with pytest.raises(ValueError):
        encode_centroid(CentroidRecord(**values))  # type: ignore[arg-type]


def test_decode_error_is_a_value_error():
    assert issubclass(CentroidDecodeError, ValueError)
