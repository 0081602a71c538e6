"""The fast frame writer (``mavsign.framing``: vehicle telemetry, agent setpoints) and the
frames around payloads packed elsewhere (``FrameWriter.payload_sender``: the fleet's
arrays) pack exactly what pymavlink packs, signed or not."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavsign.framing import FrameWriter
from vehicle_sim.fleet import DEFAULT_HOME
from vehicle_sim.vehicle import Vehicle
from vehicle_sim.vehicle.telemetry import Telemetry

KEY = bytes(range(32))
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1),
              "int16_t": (-2**15, 2**15 - 1), "uint16_t": (0, 2**16 - 1),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}


def _telemetry_messages() -> list[type[mavlink.MAVLink_message]]:
    """Every message the vehicle streams, plus a few with arrays and strings."""
    v = Vehicle(1, "ardupilot", DEFAULT_HOME)
    ids = set(Telemetry(v).senders) | {mavlink.MAVLINK_MSG_ID_STATUSTEXT,
                                        mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
                                        mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
                                        # the agent's setpoints
                                        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
                                        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT}
    return sorted((mavlink.mavlink_map[i] for i in ids), key=lambda c: c.msgname)


MESSAGES = _telemetry_messages()


def _value(ftype: str, length: int) -> st.SearchStrategy:
    if ftype == "char":
        return st.binary(max_size=length)
    if ftype == "float":
        one = st.floats(width=32, allow_nan=False)
    elif ftype == "double":
        one = st.floats(allow_nan=False)
    else:
        one = st.integers(*INT_RANGES[ftype])
    return st.lists(one, min_size=length, max_size=length) if length else one


def _fields(cls: type[mavlink.MAVLink_message]) -> st.SearchStrategy:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return st.tuples(*(_value(t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes,
                                                                strict=True)))


class _Out:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def _pair(signed: bool, seq: int, timestamp: int) -> tuple[mavlink.MAVLink, _Out,
                                                               mavlink.MAVLink, _Out]:
    """A pymavlink encoder and a frame writer's encoder in the same state."""
    out = []
    for _ in range(2):
        sink = _Out()
        mav = mavlink.MAVLink(sink, srcSystem=42, srcComponent=1)
        mav.seq = seq
        if signed:
            mav.signing.secret_key = KEY
            mav.signing.sign_outgoing = True
            mav.signing.link_id = 3
            mav.signing.timestamp = timestamp
        out += [mav, sink]
    return tuple(out)  # type: ignore[return-value]


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.msgname)
@settings(deadline=None, max_examples=20)
@given(data=st.data(), signed=st.booleans(), seq=st.integers(0, 255),
       timestamp=st.integers(0, 2**47))
def test_same_bytes_as_pymavlink(cls, data, signed, seq, timestamp):
    fields = data.draw(_fields(cls))
    ref_mav, ref_out, mav, out = _pair(signed, seq, timestamp)
    getattr(ref_mav, f"{cls.msgname.lower()}_send")(*fields)
    getattr(FrameWriter(mav, out.write), f"{cls.msgname.lower()}_send")(*fields)
    assert out.frames == ref_out.frames
    assert (mav.seq, mav.total_packets_sent, mav.total_bytes_sent) == (
        ref_mav.seq, ref_mav.total_packets_sent, ref_mav.total_bytes_sent)
    assert mav.signing.timestamp == ref_mav.signing.timestamp
    parser = mavlink.MAVLink(None)
    if signed:
        parser.signing.secret_key = KEY
    msg = parser.parse_char(out.frames[0])
    assert msg is not None and msg.get_type() == cls.msgname
    assert msg.to_dict() == mavlink.MAVLink(None).decode(bytearray(ref_out.frames[0])).to_dict()
    assert msg.get_signed() == signed


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.msgname)
@settings(deadline=None, max_examples=10)
@given(data=st.data(), signed=st.booleans(), seq=st.integers(0, 255),
       timestamp=st.integers(0, 2**47))
def test_payload_frames_as_pymavlink(cls, data, signed, seq, timestamp):
    fields = data.draw(_fields(cls))
    ref_mav, ref_out, mav, out = _pair(signed, seq, timestamp)
    msg = cls(*fields)
    ref_mav.send(msg)
    frame = ref_out.frames[0]
    payload = frame[10:10 + frame[1]]  # (after the 10-byte MAVLink 2 header)
    full = payload + bytes(cls.unpacker.size - len(payload))  # as packed, untruncated
    FrameWriter(mav, out.write).payload_sender(cls)(full)
    assert out.frames == ref_out.frames
    assert (mav.seq, mav.total_packets_sent, mav.total_bytes_sent, mav.signing.timestamp) == (
        ref_mav.seq, ref_mav.total_packets_sent, ref_mav.total_bytes_sent,
        ref_mav.signing.timestamp)


def test_defaults_as_pymavlink():
    ref_mav, ref_out, mav, out = _pair(False, 0, 0)
    ref_mav.heartbeat_send(2, 3, 4, 5, 6)  # mavlink_version defaults to 3
    FrameWriter(mav, out.write).heartbeat_send(2, 3, 4, 5, 6)
    assert out.frames == ref_out.frames


def test_wrong_field_count_is_refused():
    _, _, mav, out = _pair(False, 0, 0)
    with pytest.raises(TypeError, match="HEARTBEAT"):
        FrameWriter(mav, out.write).heartbeat_send(2, 3)
    assert out.frames == [] and mav.seq == 0


def test_out_of_range_value_is_refused_as_pymavlink_does():
    ref_mav, _, mav, out = _pair(False, 0, 0)
    with pytest.raises(struct.error):
        ref_mav.extended_sys_state_send(0, 300)
    with pytest.raises(struct.error):
        FrameWriter(mav, out.write).extended_sys_state_send(0, 300)
    assert out.frames == [] and mav.seq == 0


def test_unknown_message_is_an_attribute_error():
    _, _, mav, out = _pair(False, 0, 0)
    with pytest.raises(AttributeError):
        FrameWriter(mav, out.write).no_such_message_send  # noqa: B018
