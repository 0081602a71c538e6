"""MAVLink 2 frames around payloads packed elsewhere (the fleet's arrays pack many
vehicles' payloads at once: :mod:`vehicle_sim.batch_telemetry`).

:meth:`PayloadFrames.sender` gives, for one message type, ``send(payload)`` that writes
the frame :class:`mavsign.framing.FrameWriter` (and pymavlink) would write for the
message whose packed payload (the struct in wire order, full length) is ``payload``:
trailing zeros stripped (MAVLink 2 payload truncation, at least one byte kept), header
with the encoder's sequence, CRC-16/MCRF4XX with the message's CRC_EXTRA, and the
13-byte signature block when the encoder signs. The sequence, the signing state and the
packet counters are those of the pymavlink encoder ``mav``, so these frames interleave
with its own and the frame writer's as one stream.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

_CRC = struct.Struct("<H")
_SIGN_STAMP = struct.Struct("<BQ")  # link id, timestamp (the first 6 bytes of it used)
_MAGIC = bytes([mavlink.PROTOCOL_MARKER_V2])
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_X25_INIT = 0xFFFF
_SEQ = [bytes([i]) for i in range(256)]
_LENGTHS = [bytes([n, 0, 0]) for n in range(256)]  # payload length, no flags
_LENGTHS_SIGNED = [bytes([n, _SIGNED, 0]) for n in range(256)]
_mcrf4xx = crc16.mcrf4xx
_sha256 = hashlib.sha256


class PayloadFrames:
    """Frames of ``mav``'s system and component, each handed to ``write``."""

    def __init__(self, mav: mavlink.MAVLink, write: Callable[[bytes], None]) -> None:
        self.mav = mav
        self.write = write

    def sender(self, msg_class: type[mavlink.MAVLink_message]) -> Callable[[bytes], None]:
        """``send(payload)`` for ``msg_class``: ``payload`` its packed fields, wire order."""
        mav = self.mav
        write = self.write
        msg_id = msg_class.id
        tail = bytes([mav.srcSystem, mav.srcComponent, msg_id & 0xFF, (msg_id >> 8) & 0xFF,
                      msg_id >> 16])
        extra = bytes([msg_class.crc_extra])

        def send(payload: bytes) -> None:
            payload = payload.rstrip(b"\x00") or b"\x00"
            signing = mav.signing
            signed = signing.sign_outgoing
            body = ((_LENGTHS_SIGNED if signed else _LENGTHS)[len(payload)] + _SEQ[mav.seq]
                    + tail + payload)
            frame = _MAGIC + body + _CRC.pack(_mcrf4xx(body + extra, _X25_INIT))
            if signed:
                frame += _SIGN_STAMP.pack(signing.link_id, signing.timestamp)[:7]
                frame += _sha256(signing.secret_key + frame).digest()[:6]
                signing.timestamp += 1
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(frame)
            write(frame)

        return send
