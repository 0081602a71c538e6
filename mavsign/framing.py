"""MAVLink 2 frames packed with pre-built struct packers (the vehicles' telemetry and the
agents' setpoints: the hot paths that send).

pymavlink's ``MAVLink.<name>_send`` builds a message object and a header object, packs
them, and runs the CRC through a small class, for every message; at 50 Hz per vehicle and
hundreds of vehicles that is most of the encoding cost. :meth:`FrameWriter.sender` gives,
for one message type, a function taking the same arguments (and defaults) as pymavlink's
``<name>_send`` that writes the same bytes; ``writer.<name>_send`` is that function, built
on first use, so a :class:`FrameWriter` stands in for the encoder's ``*_send`` methods.

The bytes: the payload's struct in wire order, trailing zeros stripped (MAVLink 2 payload
truncation, at least one byte kept), header, CRC-16/MCRF4XX with the message's CRC_EXTRA
and, when the encoder signs, the 13-byte signature block (link id, 48-bit timestamp in
10 µs units, first 6 bytes of SHA-256(key + frame)). The sequence number, the signing
state and the packet counters are those of the pymavlink encoder ``mav``, so frames from
both interleave as one stream.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import operator
import struct
from collections.abc import Callable
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import ardupilotmega as mavlink

_HEAD = struct.Struct("<BBBB")  # payload length, incompat flags, compat flags, seq
_CRC = struct.Struct("<H")
_SIGN_STAMP = struct.Struct("<BQ")  # link id, timestamp (the first 6 bytes of it used)
_MAGIC = bytes([mavlink.PROTOCOL_MARKER_V2])
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_X25_INIT = 0xFFFF
_mcrf4xx = crc16.mcrf4xx
_sha256 = hashlib.sha256


@functools.cache
def _defaults(msg_class: type[mavlink.MAVLink_message]) -> tuple[Any, ...]:
    """Default values of ``<name>_encode``'s arguments (``None`` where one is required)."""
    encode = getattr(mavlink.MAVLink, f"{msg_class.msgname.lower()}_encode")
    params = list(inspect.signature(encode).parameters.values())[1:]
    if [p.name for p in params] != list(msg_class.fieldnames):
        raise ValueError(f"{msg_class.msgname}: encode arguments differ from the fields")
    return tuple(None if p.default is inspect.Parameter.empty else p.default for p in params)


@functools.cache
def _wire_order(msg_class: type[mavlink.MAVLink_message]) -> Callable[[tuple[Any, ...]],
                                                                         tuple[Any, ...]]:
    """A function from the fields in ``fieldnames`` order to the struct's items in wire
    order (arrays other than ``char[]`` are spread, one item per element)."""
    names = list(msg_class.fieldnames)
    lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths, strict=True))
    types = dict(zip(msg_class.fieldnames, msg_class.fieldtypes, strict=True))
    index = [names.index(n) for n in msg_class.ordered_fieldnames]
    spread = [lengths[n] > 0 and types[n] != "char" for n in msg_class.ordered_fieldnames]
    if not any(spread):
        if len(index) == 1:
            only = index[0]
            return lambda args: (args[only],)
        return operator.itemgetter(*index)

    def flatten(args: tuple[Any, ...]) -> tuple[Any, ...]:
        out: list[Any] = []
        for i, s in zip(index, spread, strict=True):
            if s:
                out.extend(args[i])
            else:
                out.append(args[i])
        return tuple(out)

    return flatten


class FrameWriter:
    """Packs frames of ``mav``'s system and component and hands each to ``write``."""

    def __init__(self, mav: mavlink.MAVLink, write: Callable[[bytes], None]) -> None:
        self.mav = mav
        self.write = write
        self.source = (mav.srcSystem, mav.srcComponent)
        """The (system, component) the frames are sent as (fixed when each sender is made)."""

    def __getattr__(self, name: str) -> Callable[..., None]:
        """``<message>_send``: :meth:`sender` of that message, kept for the next call."""
        cls = getattr(mavlink, f"MAVLink_{name[:-5]}_message", None) \
            if name.endswith("_send") else None
        if cls is None:
            raise AttributeError(name)
        send = self.sender(cls)
        setattr(self, name, send)
        return send

    def sender(self, msg_class: type[mavlink.MAVLink_message]) -> Callable[..., None]:
        """``send(*fields)`` for ``msg_class``, arguments as ``MAVLink.<name>_send``."""
        payload_of = msg_class.unpacker.pack
        order = _wire_order(msg_class)
        defaults = _defaults(msg_class)
        required = max((i + 1 for i, d in enumerate(defaults) if d is None), default=0)
        n_fields = len(defaults)
        name = msg_class.msgname
        send_payload = self.payload_sender(msg_class)

        def send(*args: Any) -> None:
            n = len(args)
            if n != n_fields:
                if not required <= n <= n_fields:
                    raise TypeError(f"{name}: {n} fields given, {required}..{n_fields} taken")
                args = args + defaults[n:]
            send_payload(payload_of(*order(args)))

        return send

    def payload_sender(self, msg_class: type[mavlink.MAVLink_message]
                       ) -> Callable[[bytes], None]:
        """``send(payload)`` for ``msg_class``: ``payload`` its fields packed elsewhere (the
        struct in wire order, full length; the fleet's arrays pack many vehicles' payloads
        at once: :mod:`vehicle_sim.batch_telemetry`), framed as :meth:`sender` frames."""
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
            head = _HEAD.pack(len(payload), _SIGNED if signed else 0, 0, mav.seq) + tail
            body = head + payload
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
