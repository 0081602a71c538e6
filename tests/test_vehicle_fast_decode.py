"""The receive fast path decodes exactly what pymavlink decodes, unsigned and signed (the
signature checked as pymavlink with the jam-safe guard checks it), and leaves the rest to it."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import PEER, SYSID, Rig

import mavsign
from vehicle_sim.vehicle import endpoint
from vehicle_sim.vehicle.fast_decode import FAST_MESSAGES, FrameDecoder
from vehicle_sim.vehicle.setpoints import GLOBAL_FIELDS, LOCAL_FIELDS

INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1),
              "int16_t": (-2**15, 2**15 - 1), "uint16_t": (0, 2**16 - 1),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
DECODER = FrameDecoder()
CLASSES = [mavlink.mavlink_map[i] for i in FAST_MESSAGES]


def _fields(cls: type[mavlink.MAVLink_message]) -> st.SearchStrategy:
    return st.tuples(*(st.floats(width=32, allow_nan=False) if t == "float"
                       else st.integers(*INT_RANGES[t]) for t in cls.fieldtypes))


def _frame(cls, fields, seq, sysid, compid) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    enc.seq = seq
    return bytes(cls(*fields).pack(enc))


def _reference(data: bytes) -> mavlink.MAVLink_message:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    (msg,) = parser.parse_buffer(data)
    return msg


def _same(a: mavlink.MAVLink_message, b: mavlink.MAVLink_message) -> None:
    assert type(a) is type(b)
    assert a.to_dict() == b.to_dict()
    assert vars(a.get_header()) == vars(b.get_header())
    assert a.get_msgbuf() == b.get_msgbuf() and a.get_payload() == b.get_payload()
    assert a.get_crc() == b.get_crc() and a.get_signed() == b.get_signed()
    assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (
        b.get_srcSystem(), b.get_srcComponent(), b.get_seq())


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.msgname)
@settings(deadline=None, max_examples=25)
@given(data=st.data(), seq=st.integers(0, 255), sysid=st.integers(1, 255),
       compid=st.integers(0, 255))
def test_decodes_as_pymavlink(cls, data, seq, sysid, compid):
    frame = _frame(cls, data.draw(_fields(cls)), seq, sysid, compid)
    msg = DECODER.decode(frame)
    assert msg is not None
    _same(msg, _reference(frame))


@settings(deadline=None, max_examples=80)
@given(fields=_fields(mavlink.MAVLink_set_position_target_local_ned_message),
       flip=st.integers(0, 10_000), bit=st.integers(0, 7))
def test_a_damaged_frame_is_left_to_pymavlink(fields, flip, bit):
    """Any one flipped bit (in the header, payload or CRC) fails the length, flags, type
    or CRC check (CRC-16 catches every single-bit error): pymavlink's parser decides."""
    frame = bytearray(_frame(mavlink.MAVLink_set_position_target_local_ned_message, fields,
                             1, 255, 190))
    frame[flip % len(frame)] ^= 1 << bit
    assert DECODER.decode(bytes(frame)) is None


@pytest.mark.parametrize("make", [
    lambda f: f[:-1],  # truncated
    lambda f: f + f,  # two frames in one datagram
    lambda f: f + b"\x00",  # trailing garbage
    lambda f: b"",
    lambda f: b"\xfd",
])
def test_anything_but_one_whole_frame_is_left_to_pymavlink(make):
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = bytes(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc))
    assert DECODER.decode(make(frame)) is None


def test_other_messages_signed_frames_and_mavlink1_are_left_to_pymavlink():
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    assert DECODER.decode(bytes(enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
                                .pack(enc))) is None
    assert DECODER.decode(bytes(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(
        enc, force_mavlink1=True))) is None
    enc.signing.secret_key = bytes(32)
    enc.signing.sign_outgoing = True
    assert DECODER.decode(bytes(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc))) is None


def test_a_message_with_arrays_is_refused_at_construction():
    with pytest.raises(ValueError, match="HOME_POSITION"):
        FrameDecoder([mavlink.MAVLINK_MSG_ID_HOME_POSITION])


def test_the_setpoint_field_orders_are_pymavlink_s():
    assert tuple(mavlink.MAVLink_set_position_target_local_ned_message.fieldnames) == LOCAL_FIELDS
    assert tuple(
        mavlink.MAVLink_set_position_target_global_int_message.fieldnames) == GLOBAL_FIELDS


def _airborne(flavour: str) -> Rig:
    """A vehicle 3 m up in GUIDED (ArduPilot) or OFFBOARD on velocity setpoints (PX4)."""
    rig = Rig(flavour)
    rig.take_off()
    if flavour == "px4":
        for _ in range(5):
            rig.setpoint(0xDC7)
            rig.run(0.1)
        assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
    return rig


_SETPOINT_FIELDS = {
    "target_system": st.sampled_from([SYSID, SYSID, SYSID, 0, 3]),
    "target_component": st.sampled_from([1, 1, 0, 190]),
    "type_mask": st.one_of(st.sampled_from([3135, 3576, 3527, 3520, 3072, 0xDF8, 0xDC7, 0x9C0,
                                            0x5C0, 0x1C7]),
                           st.integers(0, 2**16 - 1)),
    "coordinate_frame": st.sampled_from([1, 1, 0, 3, 5, 6, 7, 8, 9, 11, 200]),
    "lat_int": st.integers(-353_700_000, -353_500_000),
    "lon_int": st.integers(1_491_600_000, 1_491_700_000),
}
_VALUE = st.one_of(st.floats(-20.0, 20.0, width=32), st.floats(-20.0, 20.0, width=32),
                   st.floats(width=32))


def _setpoint(cls: type[mavlink.MAVLink_message]) -> st.SearchStrategy:
    return st.tuples(*(_SETPOINT_FIELDS[n] if n in _SETPOINT_FIELDS
                       else _VALUE if t == "float"
                       else st.integers(*INT_RANGES[t])
                       for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)))


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
@pytest.mark.parametrize("cls", [mavlink.MAVLink_set_position_target_local_ned_message,
                                 mavlink.MAVLink_set_position_target_global_int_message],
                         ids=lambda c: c.msgname)
@settings(deadline=None, max_examples=25)
@given(data=st.data())
def test_a_setpoint_s_fields_act_as_its_message(flavour, cls, data):
    """A setpoint frame handled from its field values (the fast path's field handlers) and
    the same frame handled as a pymavlink message leave the same target, clocks and
    counters, whatever its fields (NaN, not for this vehicle, a frame it ignores)."""
    fields = data.draw(_setpoint(cls))
    rigs = [_airborne(flavour), _airborne(flavour)]
    rigs[1].v.endpoint.field_handlers = {}  # the message path
    for rig in rigs:
        rig.send(cls(*fields))
        rig.run(0.02)
    a, b = (r.v for r in rigs)
    assert vars(a.target) == vars(b.target)
    assert a.sp_last == b.sp_last and a.stats == b.stats
    assert a.stats.setpoints_accepted + a.stats.setpoints_rejected + a.stats.setpoints_ignored \
        + a.stats.rx_not_for_us > 0


KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
WALL = 1.7e9  # s, the fixed wall clock of the signing tests (the timestamps of replies)
NOW_TS = mavsign.signing_timestamp(WALL)


def _signing_parser(key: bytes = KEY) -> mavlink.MAVLink:
    """A receiver that signs, with the jam-safe guard (as the vehicles' parsers are)."""
    mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    mav.robust_parsing = True
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = NOW_TS
    mavsign.install_guard(mav)
    return mav


def _signed_frame(msg: mavlink.MAVLink_message, key: bytes | None, timestamp: int,
                  link_id: int = 0, sysid: int = 255, compid: int = 190) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        enc.signing.secret_key = key
        enc.signing.sign_outgoing = True
        enc.signing.link_id = link_id
        enc.signing.timestamp = timestamp
    return bytes(msg.pack(enc))


def _signing_state(mav: mavlink.MAVLink) -> tuple:
    s = mav.signing
    return (dict(s.stream_timestamps), s.timestamp, s.sig_count, s.goodsig_count,
            s.badsig_count, s.unsigned_count, s.reject_count)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.msgname)
@settings(deadline=None, max_examples=25)
@given(data=st.data(), link_id=st.integers(0, 255), ahead=st.integers(-6000 * 1000 - 5, 10**9),
       sysid=st.integers(1, 255), compid=st.integers(0, 255))
def test_signed_frames_decode_as_pymavlink_checks_them(cls, data, link_id, ahead, sysid, compid):
    """A signed frame to a signing receiver: decoded, signed, and counted as pymavlink with
    the guard decodes it (a new stream's timestamp up to a minute behind ours is taken, an
    older one is not); its replay is refused, leaving the state as it was."""
    frame = _signed_frame(cls(*data.draw(_fields(cls))), KEY, NOW_TS + ahead, link_id, sysid,
                          compid)
    fast, reference = _signing_parser(), _signing_parser()
    msg = DECODER.decode(frame, fast)
    (ref,) = reference.parse_buffer(frame)
    if ahead < -6000 * 1000:
        assert msg is None and ref.get_type() == "BAD_DATA"
        assert _signing_state(fast)[:2] == _signing_state(reference)[:2]
        return
    assert msg is not None and msg.get_signed() and msg.get_link_id() == link_id
    _same(msg, ref)
    assert _signing_state(fast) == _signing_state(reference)
    assert DECODER.decode(frame, fast) is None
    assert _signing_state(fast) == _signing_state(reference)


def test_a_signing_receiver_leaves_unsigned_wrong_key_and_damaged_frames_to_pymavlink():
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    mav = _signing_parser()
    before = _signing_state(mav)
    good = _signed_frame(hb, KEY, NOW_TS + 1)
    for frame in (_signed_frame(hb, None, 0), _signed_frame(hb, OTHER_KEY, NOW_TS + 1),
                  good[:-1] + bytes([good[-1] ^ 1]), good[:-14] + good[-13:], good + good):
        assert DECODER.decode(frame, mav) is None
    assert _signing_state(mav) == before
    assert DECODER.decode(good) is None  # a receiver that does not sign: pymavlink's


_STREAMS = st.tuples(st.sampled_from([0, 0, 1, 7]), st.sampled_from([255, 255, 254]))


@st.composite
def _datagrams(draw, cls) -> list[bytes]:
    """Datagrams of one signed session: good frames of two streams whose timestamps may go
    back (replays by timestamp), frames under another key, unsigned frames, replays of
    earlier datagrams, single-bit damage, a new stream too far behind, garbage."""
    out: list[bytes] = []
    clock = {}
    for _ in range(draw(st.integers(1, 10))):
        what = draw(st.sampled_from(["good", "good", "good", "hb", "other key", "unsigned",
                                     "replay", "flip", "old stream", "garbage"]))
        link_id, sysid = draw(_STREAMS)
        ts = clock.get((link_id, sysid), NOW_TS) + draw(st.integers(-2, 3))
        clock[(link_id, sysid)] = ts
        msg = cls(*draw(_setpoint(cls)))
        if what == "hb":
            msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        if what in ("good", "hb"):
            out.append(_signed_frame(msg, KEY, ts, link_id, sysid))
        elif what == "other key":
            out.append(_signed_frame(msg, OTHER_KEY, ts, link_id, sysid))
        elif what == "unsigned":
            out.append(_signed_frame(msg, None, 0, sysid=sysid))
        elif what == "old stream":
            out.append(_signed_frame(msg, KEY, NOW_TS - 6000 * 1000 - 10, 99, sysid))
        elif what == "garbage":
            out.append(draw(st.binary(max_size=60)))
        elif out:
            frame = out[draw(st.integers(0, len(out) - 1))]
            if what == "flip" and frame:
                at = draw(st.integers(0, len(frame) - 1))
                frame = frame[:at] + bytes([frame[at] ^ (1 << draw(st.integers(0, 7)))]) \
                    + frame[at + 1:]
            out.append(frame)
    return out


def _signing_airborne(flavour: str) -> Rig:
    rig = _airborne(flavour)
    rig.v.signing._wall = lambda: WALL
    rig.v.signing.set_key(KEY, 0)
    rig.tr.sent.clear()
    return rig


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
@pytest.mark.parametrize("cls", [mavlink.MAVLink_set_position_target_local_ned_message,
                                 mavlink.MAVLink_set_position_target_global_int_message],
                         ids=lambda c: c.msgname)
@settings(deadline=None, max_examples=20)
@given(data=st.data())
def test_signed_datagrams_act_as_through_pymavlink(flavour, cls, data):
    """A signing vehicle given a session of good, forged, replayed, unsigned, damaged and
    garbage datagrams with the fast path and the same vehicle without it (every datagram
    to pymavlink) end alike: target, link clocks, every counter, the signing state and the
    bytes sent."""
    datagrams = data.draw(_datagrams(cls))
    rigs = [_signing_airborne(flavour), _signing_airborne(flavour)]
    before = rigs[0].v.stats.rx_datagrams
    for k, rig in enumerate(rigs):
        with pytest.MonkeyPatch.context() as mp:
            if k == 1:
                mp.setattr(endpoint, "_FAST", FrameDecoder(()))  # the pymavlink path
            for frame in datagrams:
                rig.v.on_datagram(frame, PEER)
                rig.run(0.01)
    a, b = (r.v for r in rigs)
    assert vars(a.target) == vars(b.target)
    assert a.sp_last == b.sp_last and a.failsafes.gcs_last_hb == b.failsafes.gcs_last_hb
    assert a.stats == b.stats
    assert _signing_state(a.endpoint.mav) == _signing_state(b.endpoint.mav)
    assert rigs[0].tr.sent == rigs[1].tr.sent
    assert a.stats.rx_datagrams == before + len(datagrams)
