"""A light decoder for the few MAVLink messages an agent receives at rate.

pymavlink decodes every message in Python: a byte-buffer state machine, the X.25 CRC one
byte at a time, field reordering and a message object with bookkeeping. An agent
receives GLOBAL_POSITION_INT at its control rate, EXTENDED_SYS_STATE at 5 Hz, HEARTBEAT,
SYS_STATUS, GPS_RAW_INT, SYSTEM_TIME and EKF_STATUS_REPORT at 1 Hz, COMMAND_ACK for each
request (and PX4's default ATTITUDE and LOCAL_POSITION_NED); at a hundred agents per
process pymavlink's decoding was a third of the process's time.

:func:`decode_datagram` takes one UDP datagram that holds exactly one whole frame of a
:data:`LIGHT_MESSAGES` type (MAVLink 1 or 2, a MAVLink 2 payload truncated of its trailing
zeros, signed or not) and returns a :class:`LightMessage` with the same field values and
the same accessors the link uses as pymavlink's message (property-tested against
pymavlink's own decoding in ``tests/test_link_light.py``). Everything else (another type,
two frames in one datagram, a bad CRC, unknown incompatibility flags, an unsigned or
unauthentic frame on a signing link) returns None, and the link hands the bytes to
pymavlink, which decodes or rejects them as before. The CRC is computed in C
(``fastcrc``, see :func:`x25_crc`); the message layouts (wire order, CRC extra byte,
sizes) are read from pymavlink's own message classes.

Signing: on a link with a key, only a signed frame whose signature the link's own
check accepts (``mav.check_signature``, the jam-safe :func:`mavsign.check_signature` the
link installs) is decoded here, with pymavlink's signing counters updated as pymavlink
would; a frame that fails goes to pymavlink, which checks it again and rejects it (the
jam-safe check leaves no trace of a rejected frame, so the second check sees the same
state).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import msgspec
from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavsign

LIGHT_MESSAGES = (
    mavlink.MAVLink_heartbeat_message,
    mavlink.MAVLink_global_position_int_message,
    mavlink.MAVLink_attitude_message,
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_extended_sys_state_message,
    mavlink.MAVLink_sys_status_message,
    mavlink.MAVLink_gps_raw_int_message,
    mavlink.MAVLink_system_time_message,
    mavlink.MAVLink_ekf_status_report_message,
    mavlink.MAVLink_command_ack_message,
)
"""The pymavlink message classes decoded here (fixed-size: no arrays, no strings)."""

V1_MARKER = mavlink.PROTOCOL_MARKER_V1
V2_MARKER = mavlink.PROTOCOL_MARKER_V2
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN

_X25_INIT = 0xFFFF
_mcrf4xx = crc16.mcrf4xx
_V2_HEADER = struct.Struct("<BBBBBBBHB")
"""magic, payload length, incompatibility and compatibility flags, seq, system, component,
message id (low 16 bits, high 8)."""
_ZEROS = bytes(255)  # a truncated payload's trailing zeros


def x25_crc(data: bytes) -> int:
    """MAVLink's checksum of ``data``: CRC-16/MCRF4XX (X.25: polynomial 0x1021 reflected,
    initial 0xFFFF, no final XOR), as pymavlink's ``x25crc``, computed in C (``fastcrc``)."""
    return _mcrf4xx(data, _X25_INIT)


class LightMessage(msgspec.Struct, gc=False):
    """A decoded message: the fields as attributes (pymavlink's names and values) and the
    accessors of a pymavlink message that the link reads.

    Each light type is a subclass (:func:`_message_class`) whose fields are the message's,
    after these five; a struct is built in C, several times faster than a plain object
    given its fields one by one (it holds numbers and bytes only: no cycles for the
    garbage collector to track).
    """

    _seq: int
    _src: int
    _comp: int
    _buf: bytes
    """The whole frame as received (header, payload, CRC, signature)."""
    _signed: bool

    _name = ""
    _msgid = -1

    def get_type(self) -> str:
        return self._name

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._msgid

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._comp

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytearray:
        """The whole frame as received (header, payload, CRC, signature)."""
        return bytearray(self._buf)

    def get_signed(self) -> bool:
        return self._signed

    def get_link_id(self) -> int | None:
        """The signature's link id (None for an unsigned frame)."""
        return self._buf[-SIGNATURE_LEN] if self._signed else None

    def __repr__(self) -> str:
        fields = {k: v for k, v in msgspec.structs.asdict(self).items()
                  if not k.startswith("_")}
        return f"{self._name} {fields}"


def _message_class(cls: Any) -> type[LightMessage]:
    """The :class:`LightMessage` subclass of pymavlink's message class ``cls``: its fields
    in wire order (the order the payload's struct unpacks them in)."""
    return msgspec.defstruct(cls.msgname, [(name, Any) for name in cls.ordered_fieldnames],
                             bases=(LightMessage,), gc=False,
                             namespace={"_name": cls.msgname, "_msgid": cls.id})


@dataclass(frozen=True)
class _Layout:
    """One message type on the wire, from pymavlink's class."""

    unpacker: struct.Struct
    """The payload's fields in wire order (pymavlink's ``ordered_fieldnames``)."""
    crc_extra: bytes
    message: type[LightMessage]


def _layout(cls: Any) -> _Layout:
    if sum(cls.lengths) != len(cls.lengths) or "s" in cls.unpacker.format:
        raise ValueError(f"{cls.msgname}: arrays and strings are left to pymavlink")
    return _Layout(cls.unpacker, bytes((cls.crc_extra,)), _message_class(cls))


_LAYOUTS: dict[int, _Layout] = {cls.id: _layout(cls) for cls in LIGHT_MESSAGES}


def decode_datagram(data: bytes, mav: Any) -> LightMessage | None:
    """The message in ``data`` (one datagram), or None to leave it to pymavlink.

    ``mav`` is the link's pymavlink ``MAVLink`` object, for its signing state. See the
    module docstring for what is decoded here.
    """
    size = len(data)
    if size < 8:
        return None
    marker = data[0]
    if marker == V2_MARKER:
        if size < 12:
            return None
        _, length, flags, _, seq, src, comp, low, high = _V2_HEADER.unpack_from(data)
        if flags & ~SIGNED:
            return None
        signed = bool(flags & SIGNED)
        end = 10 + length
        if size != end + 2 + (SIGNATURE_LEN if signed else 0):
            return None
        layout = _LAYOUTS.get(low | (high << 16))
        start = 10
    elif marker == V1_MARKER:
        length = data[1]
        end = 6 + length
        if size != end + 2:
            return None
        signed = False
        layout = _LAYOUTS.get(data[5])
        seq, src, comp, start = data[2], data[3], data[4], 6
    else:
        return None
    if layout is None:
        return None
    if _mcrf4xx(data[1:end] + layout.crc_extra, _X25_INIT) != data[end] | (data[end + 1] << 8):
        return None
    signing = mav.signing
    if signing.secret_key is not None:
        if not signed or not getattr(mav, mavsign.JAM_SAFE, False) \
                or not mav.check_signature(bytearray(data), src, comp):
            return None
        signing.sig_count += 1
        signing.goodsig_count += 1
    elif signed:
        signing.sig_count += 1
    unpacker = layout.unpacker
    need = unpacker.size
    if length == need:
        values = unpacker.unpack_from(data, start)
    elif length < need:  # MAVLink 2 truncated the payload's trailing zeros
        values = unpacker.unpack(data[start:end] + _ZEROS[:need - length])
    else:
        values = unpacker.unpack_from(data, start)  # a longer payload: extensions unknown here
    return layout.message(seq, src, comp, bytes(data), signed, *values)
