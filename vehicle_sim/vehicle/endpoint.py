"""A vehicle's MAVLink endpoint: UDP peers, one parser per peer, the receive filter.

Every datagram is parsed by the parser of the peer it came from (a datagram is a whole
number of frames; a leftover is a truncated frame and is dropped), except that one frame
of a type an agent sends at rate (heartbeat, setpoints) is decoded by
:class:`~.fast_decode.FrameDecoder` when it is unsigned to a vehicle that does not sign,
or signed with a good signature (checked against the shared signing state) to one that
does: a setpoint to its field values alone, for a handler of ``field_handlers``. A
message addressed to another system or component is dropped; the rest go to the message
table (``handlers``: message id -> callable). Whatever arrives, the endpoint never raises:
each drop moves a counter in :class:`VehicleStats`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavsign.framing import FrameWriter
from vehicle_sim.vehicle.fast_decode import FrameDecoder

AUTOPILOT_COMPONENT = 1  # the only component a simulated vehicle has
_FAST = FrameDecoder()


@dataclass
class VehicleStats:
    """Counters of one vehicle's receive path and output (all counts since start)."""

    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad_crc: int = 0
    rx_bad_data: int = 0
    rx_truncated: int = 0
    rx_unknown_msgid: int = 0
    rx_not_for_us: int = 0
    rx_peer_rejected: int = 0
    rx_handler_errors: int = 0
    rx_unsigned_rejected: int = 0
    rx_bad_signature: int = 0
    rx_unsigned_accepted: int = 0
    setup_signing_accepted: int = 0
    setup_signing_refused: int = 0
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    setpoints_ignored: int = 0
    params_refused: int = 0  # PARAM_SET of an unknown name, the wrong type or a NaN
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def rx_dropped(self) -> int:
        """Every message or byte run the receive path dropped."""
        return (self.rx_bad_crc + self.rx_bad_data + self.rx_truncated + self.rx_unknown_msgid
                + self.rx_not_for_us + self.rx_peer_rejected + self.rx_handler_errors
                + self.rx_unsigned_rejected + self.rx_bad_signature)


@functools.cache
def _targets(msg_id: int) -> tuple[str, int | None, int | None]:
    """Message ``msg_id``'s name and the indices of its target_system and target_component
    among its ``fieldnames`` (``None``: it has none)."""
    cls = mavlink.mavlink_map[msg_id]
    names = list(cls.fieldnames)
    ts = names.index("target_system") if "target_system" in names else None
    tc = names.index("target_component") if "target_component" in names else None
    return cls.msgname, ts, tc


@dataclass
class _Peer:
    parser: mavlink.MAVLink
    last_seen: float


class _Sink:
    """File-like object given to pymavlink: every packed packet goes to the endpoint."""

    __slots__ = ("_emit",)

    def __init__(self, emit: Callable[[bytes], None]) -> None:
        self._emit = emit

    def write(self, buf: bytes) -> None:
        self._emit(buf)


class Endpoint:
    """The UDP side of one vehicle (system ``sysid``, component 1).

    ``mav`` is the pymavlink encoder and ``frames`` its fast stand-in for ``*_send`` (one
    sequence and signing state); what either packs is sent to every live peer and every
    ``--out`` endpoint and written to the tlog. At most ``max_peers`` peers are answered;
    one silent for ``peer_timeout`` s is forgotten.
    """

    def __init__(self, sysid: int, handlers: dict[int, Callable[[Any], None]],
                 max_peers: int = 8, peer_timeout: float = 10.0) -> None:
        self.sysid = sysid
        self.handlers = handlers
        self.max_peers = max_peers
        self.peer_timeout = peer_timeout
        self.stats = VehicleStats()
        self.mav = mavlink.MAVLink(_Sink(self.emit), srcSystem=sysid,
                                   srcComponent=AUTOPILOT_COMPONENT)
        self.frames = FrameWriter(self.mav, self.emit)
        self.peers: dict[tuple[str, int], _Peer] = {}
        self.outs: list[tuple[str, int]] = []
        self.transport: Any = None
        self.tlog: Any = None
        self.signing: Any = None
        self.field_handlers: dict[int, Callable[[tuple[Any, ...]], None]] = {}
        """Message id -> handler of the field values (``fieldnames`` order) of a frame the
        fast path decodes: it takes the place of that id's ``handlers`` entry there."""

    def attach(self, transport: Any, outs: list[tuple[str, int]], tlog: Any = None) -> None:
        """Give the endpoint its bound UDP transport, --out endpoints and optional tlog."""
        self.transport = transport
        self.outs = list(outs)
        self.tlog = tlog

    def emit(self, buf: bytes) -> None:
        """Send one packed frame to every live peer and ``--out`` endpoint; tlog it."""
        stats = self.stats
        stats.tx_messages += 1
        stats.tx_bytes += len(buf)
        tr = self.transport
        if tr is not None:
            for addr in self.peers:
                try:
                    tr.sendto(buf, addr)
                except OSError:
                    stats.tx_errors += 1
            for addr in self.outs:
                try:
                    tr.sendto(buf, addr)
                except OSError:
                    stats.tx_errors += 1
        if self.tlog is not None:
            self.tlog.write(buf)

    def receive(self, data: bytes, addr: tuple[str, int], now: float) -> None:
        """Parse one UDP datagram from ``addr`` (at ``now``, s) and dispatch its messages."""
        self.stats.rx_datagrams += 1
        addr = (addr[0], addr[1])
        peer = self.peers.get(addr)
        if peer is None:
            if addr in self.outs:
                peer = _Peer(self._new_parser(), now)
            elif len(self.peers) >= self.max_peers:
                self.stats.rx_peer_rejected += 1
                return
            else:
                peer = _Peer(self._new_parser(), now)
                self.peers[addr] = peer
        peer.last_seen = now
        parser = peer.parser
        signing = self.signing
        frame = _FAST.frame(data, None if signing is None or not signing.enabled else parser)
        if frame is not None:
            parser.total_bytes_received += len(data)
            parser.total_packets_received += 1
            handler = self.field_handlers.get(frame[0])
            if handler is None:
                self.dispatch(_FAST.message(data, frame))
            else:
                self._dispatch_fields(frame[0], frame[3], data, handler)
            return
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            self.stats.rx_bad_data += 1
            msgs = []
        if parser.buf_len() > 0:
            self.stats.rx_truncated += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        for msg in msgs:
            self.dispatch(msg)

    def use_signing(self, signing: Any) -> None:
        """Sign and check with ``signing`` (a :class:`~.signing.VehicleSigning`): the
        encoder and every parser, present and future, share its state."""
        self.signing = signing
        signing.attach(self.mav)
        for peer in self.peers.values():
            signing.attach(peer.parser)

    def _new_parser(self) -> mavlink.MAVLink:
        p = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=AUTOPILOT_COMPONENT)
        p.robust_parsing = True
        if self.signing is not None:
            self.signing.attach(p)
        return p

    def dispatch(self, msg: Any) -> None:
        """Filter one parsed message and hand it to its handler; errors are counted."""
        stats = self.stats
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
            reason = str(getattr(msg, "reason", ""))
            if "signature" in reason:
                data = getattr(msg, "data", b"")
                signed = len(data) > 2 and data[0] == mavlink.PROTOCOL_MARKER_V2 and (
                    data[2] & mavlink.MAVLINK_IFLAG_SIGNED)
                if signed:
                    stats.rx_bad_signature += 1
                else:
                    stats.rx_unsigned_rejected += 1
            elif "CRC" in reason:
                stats.rx_bad_crc += 1
            else:
                stats.rx_bad_data += 1
            return
        if mid == mavlink.MAVLINK_MSG_ID_UNKNOWN:
            stats.rx_unknown_msgid += 1
            return
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, self.sysid):
            stats.rx_not_for_us += 1
            return
        tc = getattr(msg, "target_component", None)
        if tc is not None and ts is not None and tc not in (0, AUTOPILOT_COMPONENT):
            stats.rx_not_for_us += 1
            return
        stats.rx_messages += 1
        name = msg.get_type()
        stats.by_type[name] = stats.by_type.get(name, 0) + 1
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))
        handler = self.handlers.get(mid)
        if handler is None:
            return
        try:
            handler(msg)
        except Exception:
            stats.rx_handler_errors += 1

    def _dispatch_fields(self, msg_id: int, values: tuple[Any, ...], data: bytes,
                         handler: Callable[[tuple[Any, ...]], None]) -> None:
        """:meth:`dispatch` of the frame ``data`` decoded to its field ``values``."""
        stats = self.stats
        name, ts_at, tc_at = _targets(msg_id)
        if ts_at is not None:
            if values[ts_at] not in (0, self.sysid):
                stats.rx_not_for_us += 1
                return
            if tc_at is not None and values[tc_at] not in (0, AUTOPILOT_COMPONENT):
                stats.rx_not_for_us += 1
                return
        stats.rx_messages += 1
        stats.by_type[name] = stats.by_type.get(name, 0) + 1
        if self.tlog is not None:
            self.tlog.write(data)
        try:
            handler(values)
        except Exception:
            stats.rx_handler_errors += 1

    def expire_peers(self, now: float) -> None:
        """Forget peers silent for longer than ``peer_timeout``; flush the tlog."""
        for addr in [a for a, p in self.peers.items() if now - p.last_seen > self.peer_timeout]:
            del self.peers[addr]
        if self.tlog is not None:
            self.tlog.flush()
