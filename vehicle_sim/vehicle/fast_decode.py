"""A decoder for the few messages a vehicle receives at rate (the receive hot path).

An agent sends each vehicle a setpoint per control tick and a heartbeat a second; through
pymavlink's byte-by-byte parser each costs several times the handling of it.
:class:`FrameDecoder` takes a datagram that is exactly one unsigned MAVLink 2 frame of one
of a few message types, checks its length and CRC-16/MCRF4XX (with CRC_EXTRA), and builds
the same pymavlink message object ``MAVLink.decode`` would (fields, header, buffer, CRC),
or gives its field values alone (:meth:`FrameDecoder.frame`: the setpoints' handlers take
them without a message object). A receiver that signs takes signed frames only: their
signature is checked as pymavlink's ``decode`` checks it with the jam-safe guard installed
(:func:`mavsign.check_signature`: the hash, then the replay rules per (link id, sysid,
compid); an authentic frame updates the stream's timestamp and counts in ``sig_count`` and
``goodsig_count``), after the CRC as there. Anything else - another type, an unsigned
frame to a receiver that signs or a signed one to a receiver that does not, a bad or
replayed signature, a malformed frame, several frames, a bad CRC - gives ``None``, and
the caller parses the datagram with pymavlink as before, so every error path and its
counter stay pymavlink's (a rejected signature leaves the signing state as it was, so
pymavlink's check of the same frame decides alike).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Iterable
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavsign.guard import check_signature

_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
HEADER_LEN = mavlink.HEADER_LEN_V2
_X25_INIT = 0xFFFF
_mcrf4xx = crc16.mcrf4xx
FAST_MESSAGES = (mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                 mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
                 mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT)
"""What an agent sends at rate: heartbeats and setpoints."""
INPUT_MESSAGES = frozenset(FAST_MESSAGES)
"""The same as a set: their handlers change a vehicle's target and link clocks (GCS
heartbeat, offboard signal), never its flight state, and leave no work for a later
``service`` (what they answer, a refusal's STATUSTEXT, goes out at once)."""
_FRAME_LENGTH = [-1] * 256  # bytes of a MAVLink 2 frame around its payload, by incompat flags
_FRAME_LENGTH[0] = HEADER_LEN + 2  # header and CRC
_FRAME_LENGTH[mavlink.MAVLINK_IFLAG_SIGNED] = HEADER_LEN + 2 + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN


def is_input_frame(data: bytes) -> bool:
    """``data`` is one MAVLink 2 frame (signed or not; by its length, CRC and signature
    unchecked) of a message of :data:`INPUT_MESSAGES`."""
    n = len(data)
    return (n >= HEADER_LEN + 2 and data[0] == _MAGIC_V2 and n == _FRAME_LENGTH[data[2]] + data[1]
            and data[7] | (data[8] << 8) | (data[9] << 16) in INPUT_MESSAGES)


class _Type:
    """One message type: its class, struct, CRC_EXTRA and field order."""

    __slots__ = ("cls", "extra", "id", "order", "size", "unpack", "unpack_from", "zeros")

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        if any(n != 1 for n in cls.lengths) or "char" in cls.fieldtypes:
            raise ValueError(f"{cls.msgname}: only messages without arrays are decoded here")
        self.cls = cls
        self.id = cls.id
        self.unpack = cls.unpacker.unpack
        self.unpack_from = cls.unpacker.unpack_from
        self.size = cls.unpacker.size
        self.zeros = bytes(self.size)
        self.extra = bytes([cls.crc_extra])
        orders = list(cls.orders)
        self.order: Callable[[tuple[Any, ...]], Any] = (
            operator.itemgetter(*orders) if len(orders) > 1 else (lambda t: (t[orders[0]],)))


Frame = tuple[int, tuple[int, ...], int, tuple[Any, ...]]
"""A checked frame: message id, header fields, CRC, field values (:meth:`FrameDecoder.frame`)."""


class FrameDecoder:
    """Decodes single MAVLink 2 frames of the message ids ``ids`` (unsigned, or signed and
    checked against a receiver's signing state)."""

    def __init__(self, ids: Iterable[int] = FAST_MESSAGES) -> None:
        self._types = {mid: _Type(mavlink.mavlink_map[mid]) for mid in ids}

    def frame(self, data: bytes, mav: Any = None) -> Frame | None:
        """``data`` split and checked: (message id, header fields as ``_HEADER`` unpacks
        them, CRC, field values in the message class's ``fieldnames`` order), or ``None``
        when it is not one frame of these types with a good length and CRC that ``mav``
        accepts. ``mav`` is the receiving pymavlink ``MAVLink`` object when it signs
        (``signing.secret_key`` set): then only a signed frame whose signature
        :func:`mavsign.check_signature` accepts is taken; ``None``: only an unsigned one."""
        n = len(data)
        if n < HEADER_LEN + 3 or data[0] != _MAGIC_V2:
            return None
        header = _HEADER.unpack_from(data)
        mlen = header[1]
        kind = self._types.get(header[7] | (header[8] << 16))
        if kind is None:
            return None
        if mav is None:
            if header[2] != 0 or n != HEADER_LEN + mlen + 2:
                return None
        elif header[2] != _SIGNED or n != HEADER_LEN + mlen + 2 + _SIGNATURE_LEN:
            return None
        end = HEADER_LEN + mlen
        crc = data[end] | (data[end + 1] << 8)
        if _mcrf4xx(data[1:end] + kind.extra, _X25_INIT) != crc:
            return None
        if mav is not None:
            if not check_signature(mav, data, header[5], header[6]):
                return None
            signing = mav.signing
            signing.sig_count += 1
            signing.goodsig_count += 1
        if mlen >= kind.size:
            values = kind.unpack_from(data, HEADER_LEN)  # (a longer payload's extensions cut)
        else:  # MAVLink 2 truncated the payload's trailing zeros
            values = kind.unpack(data[HEADER_LEN:end] + kind.zeros[mlen:])
        return kind.id, header, crc, kind.order(values)

    def message(self, data: bytes, frame: Frame) -> mavlink.MAVLink_message:
        """The pymavlink message of ``data``, whose :meth:`frame` is ``frame``."""
        msg_id, header, crc, values = frame
        _, mlen, incompat, compat, seq, src_system, src_component, _, _ = header
        m = self._types[msg_id].cls(*values)
        signed = incompat == _SIGNED
        m._signed = signed
        msgbuf = bytearray(data)
        m._msgbuf = msgbuf
        if signed:
            m._link_id = data[-_SIGNATURE_LEN]
            m._payload = msgbuf[6:-(2 + _SIGNATURE_LEN)]  # as pymavlink's decode slices it
        else:
            m._payload = msgbuf[6:-2]
        m._crc = crc
        m._header = mavlink.MAVLink_header(msg_id, incompat, compat, mlen, seq, src_system,
                                           src_component)
        return m

    def decode(self, data: bytes, mav: Any = None) -> mavlink.MAVLink_message | None:
        """The message ``data`` holds, or ``None`` when :meth:`frame` refuses it
        (pymavlink's parser decides then)."""
        frame = self.frame(data, mav)
        return None if frame is None else self.message(data, frame)
