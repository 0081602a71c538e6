"""The light MAVLink decoder agrees with pymavlink's own decoding, message for message.

Frames are packed by pymavlink (MAVLink 1 and 2, MAVLink 2 payloads truncated of their
trailing zeros, signed or not) and decoded both ways; mutated frames are either refused
by the light decoder or decoded exactly as pymavlink decodes them.
"""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc

import mavsign
from swarm_bridge.link.light import LIGHT_MESSAGES, decode_datagram, x25_crc

KEY = bytes(range(32))
SIGN_TIME = 600_000_000_000  # 10 µs units since 2015 (about 2016-11)

_RANGES = {"B": (0, 255), "b": (-128, 127), "H": (0, 0xFFFF), "h": (-0x8000, 0x7FFF),
           "I": (0, 0xFFFFFFFF), "i": (-0x80000000, 0x7FFFFFFF),
           "Q": (0, 0xFFFFFFFFFFFFFFFF), "q": (-0x8000000000000000, 0x7FFFFFFFFFFFFFFF)}


class _Sink:
    def write(self, data: bytes) -> None:
        pass


def _value(code: str) -> st.SearchStrategy:
    if code in "fd":
        return st.one_of(st.just(0.0), st.floats(width=32 if code == "f" else 64))
    low, high = _RANGES[code]
    return st.one_of(st.just(0), st.integers(low, high))  # zeros make MAVLink 2 truncate


@st.composite
def messages(draw: st.DrawFn) -> object:
    """A pymavlink message of a light type with arbitrary field values."""
    cls = draw(st.sampled_from(LIGHT_MESSAGES))
    codes = dict(zip(cls.ordered_fieldnames, cls.unpacker.format.lstrip("<"), strict=True))
    return cls(*[draw(_value(codes[name])) for name in cls.fieldnames])


def _sender(src: int, comp: int, signed: bool, link_id: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(_Sink(), srcSystem=src, srcComponent=comp)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = SIGN_TIME
    return mav


def _receiver(signing: bool) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(_Sink())
    mav.robust_parsing = True
    if signing:
        mav.signing.secret_key = KEY
        mav.signing.timestamp = SIGN_TIME
        mavsign.install_guard(mav)
    return mav


def _pymavlink(frame: bytes, signing: bool) -> object:
    """pymavlink's decoding of one datagram on a fresh receiver (None: nothing complete)."""
    return _receiver(signing).parse_char(frame)


def _same_value(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<f", a) == struct.pack("<f", b) or (math.isnan(a) and math.isnan(b))
    return a == b


def _assert_same(light: object, reference: object) -> None:
    assert reference is not None and reference.get_type() == light.get_type()
    for name in reference.get_fieldnames():
        assert _same_value(getattr(light, name), getattr(reference, name)), name
    assert light.get_srcSystem() == reference.get_srcSystem()
    assert light.get_srcComponent() == reference.get_srcComponent()
    assert light.get_seq() == reference.get_seq()
    assert light.get_msgId() == reference.get_msgId()
    assert light.get_msgbuf() == reference.get_msgbuf()
    assert light.get_signed() == reference.get_signed()
    assert light.get_link_id() == reference.get_link_id()


@settings(max_examples=120, deadline=None)
@given(msg=messages(), v1=st.booleans(), seq=st.integers(0, 255), src=st.integers(1, 255),
       comp=st.integers(0, 255))
def test_unsigned_frames_decode_as_pymavlink_decodes_them(msg: object, v1: bool, seq: int,
                                                          src: int, comp: int) -> None:
    sender = _sender(src, comp, signed=False)
    sender.seq = seq
    frame = bytes(msg.pack(sender, force_mavlink1=v1))
    light = decode_datagram(frame, _receiver(signing=False))
    assert light is not None
    _assert_same(light, _pymavlink(frame, signing=False))


@settings(max_examples=80, deadline=None)
@given(msg=messages(), src=st.integers(1, 255), comp=st.integers(0, 255),
       link_id=st.integers(0, 255))
def test_signed_frames_are_verified_and_decode_as_pymavlink(msg: object, src: int, comp: int,
                                                            link_id: int) -> None:
    frame = bytes(msg.pack(_sender(src, comp, signed=True, link_id=link_id)))
    receiver = _receiver(signing=True)
    light = decode_datagram(frame, receiver)
    assert light is not None and light.get_signed()
    _assert_same(light, _pymavlink(frame, signing=True))
    assert receiver.signing.goodsig_count == 1 and receiver.signing.sig_count == 1
    assert decode_datagram(frame, receiver) is None  # a replay is pymavlink's to refuse


@settings(max_examples=120, deadline=None)
@given(msg=messages(), signed=st.booleans(), data=st.data())
def test_mutated_frames_are_refused_or_decoded_as_pymavlink(msg: object, signed: bool,
                                                           data: st.DataObject) -> None:
    frame = bytearray(msg.pack(_sender(7, 1, signed=signed)))
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(0, len(frame) - 1))
        frame[at] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        frame = frame[: data.draw(st.integers(0, len(frame)))]
    light = decode_datagram(bytes(frame), _receiver(signing=signed))
    if light is not None:
        _assert_same(light, _pymavlink(bytes(frame), signing=signed))


@settings(max_examples=40, deadline=None)
@given(msg=messages())
def test_a_signing_link_leaves_unsigned_and_forged_frames_to_pymavlink(msg: object) -> None:
    receiver = _receiver(signing=True)
    unsigned = bytes(msg.pack(_sender(7, 1, signed=False)))
    assert decode_datagram(unsigned, receiver) is None
    forged = _sender(7, 1, signed=True)
    forged.signing.secret_key = bytes(32)
    assert decode_datagram(bytes(msg.pack(forged)), receiver) is None
    assert receiver.signing.stream_timestamps == {}
    rejected = _pymavlink(unsigned, signing=True)
    assert rejected.get_type() == "BAD_DATA"


def test_other_messages_and_two_frames_in_one_datagram_go_to_pymavlink() -> None:
    sender = _sender(7, 1, signed=False)
    text = mavlink.MAVLink_statustext_message(6, b"PreArm: waiting")
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3)
    receiver = _receiver(signing=False)
    assert decode_datagram(bytes(text.pack(sender)), receiver) is None
    one = bytes(heartbeat.pack(sender))
    assert decode_datagram(one + one, receiver) is None
    assert decode_datagram(one, receiver).custom_mode == 4


@given(st.binary(max_size=300))
def test_the_checksum_is_pymavlinks(data: bytes) -> None:
    assert x25_crc(data) == x25crc(data).crc
