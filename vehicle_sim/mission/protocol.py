"""The MAVLink mission transfer protocol, vehicle side, as ArduPilot and PX4 answer it.

:class:`MissionProtocol` takes decoded pymavlink messages (:meth:`MissionProtocol.handle`)
and a clock (:meth:`MissionProtocol.update` for re-requests and timeouts) and answers
through two callables: ``send(message)`` and ``statustext(text, severity)``. It never
raises out of these: a bad item is answered with the MAV_MISSION_RESULT the real
autopilot gives. One transfer runs at a time, keyed by the peer's (sysid, compid).

The two flavours differ where the real autopilots differ (sources:
ArduPilot ``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` and ``GCS_Common.cpp``; PX4
``src/modules/mavlink/mavlink_mission.cpp``):

- ArduPilot keeps home as item 0 (the count includes it; a download of item 0 gives
  home; MISSION_CLEAR_ALL leaves 0 items until home is written again on arming), answers
  downloads without state, requests items with the legacy MISSION_REQUEST, writes each
  item through as it arrives (a broken upload leaves the items it got), sends MISSION_ACK
  INVALID_SEQUENCE for an item out of order, restarts an upload on a new MISSION_COUNT
  from the same peer, ignores the peer's MISSION_ACK during an upload, re-requests after
  1 s and cancels after 8 s of silence (checked against ArduCopter 4.7 SITL). Fence and
  rally: the answers of an ArduPilot without those libraries (MISSION_ACK UNSUPPORTED;
  item requests unanswered).
- PX4 runs a download as a transfer (requests must be the next or the repeated item),
  requests items with MISSION_REQUEST_INT until the peer speaks the float form, ignores an
  item out of order, re-requests after 0.25 s and drops the transfer after 5 s with
  "Operation timeout"; items that arrive with no transfer get "IGN MISSION_ITEM: No
  transfer". Fence and rally are stored (PX4 always has them), not enforced.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission.items import ItemError, MissionItem, from_message, to_message

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
ALL_TYPES = mavlink.MAV_MISSION_TYPE_ALL

GUIDED_GOTO = 2  # MISSION_ITEM.current: ArduPilot guided-mode waypoint
GUIDED_ALT = 3  # MISSION_ITEM.current: ArduPilot guided altitude change

# commands the simulator's executor flies; every other command is refused on upload with
# MAV_MISSION_UNSUPPORTED, as both autopilots refuse a command they cannot decode
MISSION_COMMANDS = frozenset((
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_JUMP,
    mavlink.MAV_CMD_DO_CHANGE_SPEED,
))
FENCE_COMMANDS = frozenset((
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT,
))
RALLY_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_RALLY_POINT,))
_COMMANDS_BY_TYPE = {MISSION: MISSION_COMMANDS, FENCE: FENCE_COMMANDS, RALLY: RALLY_COMMANDS}

_MSG_TYPES = frozenset((
    "MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST",
))

Peer = tuple[int, int]
Home = Callable[[], MissionItem]


@dataclass(frozen=True)
class TransferPolicy:
    """How one autopilot runs mission transfers.

    stored_types : mission types kept; others are answered as unsupported.
    home_item0 : ArduPilot's home as item 0 of the mission.
    max_items : largest MISSION_COUNT accepted per type (MAV_MISSION_NO_SPACE above).
    retry_s : a requested item not received after this long is requested again, s.
    timeout_s : a transfer silent for this long is given up, s.
    stateful_download : PX4's download transfer (requests must come in order).
    request_int : ask for items with MISSION_REQUEST_INT (PX4) or MISSION_REQUEST.
    write_through : ArduPilot stores each item as it arrives; PX4 swaps the whole
        mission in when the upload completes.
    partial_write : MISSION_WRITE_PARTIAL_LIST is answered (ArduPilot); PX4's
        mavlink_mission has no handler for it and ignores it.
    """

    name: str
    stored_types: frozenset[int]
    home_item0: bool
    max_items: dict[int, int]
    retry_s: float
    timeout_s: float
    stateful_download: bool
    request_int: bool
    write_through: bool
    partial_write: bool


ARDUPILOT_TRANSFER = TransferPolicy(
    name="ardupilot", stored_types=frozenset((MISSION,)), home_item0=True,
    max_items={MISSION: 724}, retry_s=1.0, timeout_s=8.0, stateful_download=False,
    request_int=False, write_through=True, partial_write=True)
PX4_TRANSFER = TransferPolicy(
    name="px4", stored_types=frozenset((MISSION, FENCE, RALLY)), home_item0=False,
    max_items={MISSION: 2000, FENCE: 64, RALLY: 8}, retry_s=0.25, timeout_s=5.0,
    stateful_download=True, request_int=True, write_through=False,
    partial_write=False)


@dataclass
class Mission:
    """The stored items of each mission type and the current mission item.

    ``items[MISSION]`` holds the uploaded items; with ``home_item0`` item 0 is a
    placeholder the protocol answers with home. ``version`` counts every change, so an
    executor can notice a new mission; ``current`` is the MISSION_CURRENT sequence.
    """

    items: dict[int, list[MissionItem]] = field(default_factory=dict)
    current: int = 0
    version: int = 0

    def of(self, mission_type: int) -> list[MissionItem]:
        return self.items.get(mission_type, [])

    def put(self, mission_type: int, item: MissionItem) -> None:
        """Replace item ``item.seq`` or append it (ArduPilot's write-through upload)."""
        items = self.items.setdefault(mission_type, [])
        if item.seq < len(items):
            items[item.seq] = item
        else:
            items.append(item)
        self.version += 1

    def replace(self, mission_type: int, items: list[MissionItem], current: int = 0) -> None:
        self.items[mission_type] = list(items)
        if mission_type == MISSION:
            self.current = current
        self.version += 1


@dataclass
class _Transfer:
    peer: Peer
    mission_type: int
    count: int
    upload: bool
    seq: int = 0  # upload: next item expected; download: next item to be requested
    items: list[MissionItem] = field(default_factory=list)
    current: int = 0
    last_recv: float = 0.0
    last_sent: float = 0.0


@dataclass
class ProtocolStats:
    """Counters of the mission protocol (since start)."""

    uploads: int = 0
    downloads: int = 0
    cancelled: int = 0
    timeouts: int = 0
    refused_items: int = 0
    guided_items: int = 0


class MissionProtocol:
    """The mission transfer handler of one vehicle (see the module docstring).

    Parameters
    ----------
    policy : :data:`ARDUPILOT_TRANSFER` or :data:`PX4_TRANSFER`.
    send : sends one pymavlink message object.
    statustext : sends a STATUSTEXT (text, MAV_SEVERITY).
    home : the home position as a mission item (ArduPilot item 0).
    guided : ArduPilot guided item (``current`` 2 or 3): True when it was taken.
    set_current : MISSION_SET_CURRENT accepted for this sequence: True when taken.
    """

    def __init__(self, policy: TransferPolicy, send: Callable[[Any], None],
                 statustext: Callable[[str, int], None], home: Home,
                 guided: Callable[[MissionItem], bool] | None = None,
                 set_current: Callable[[int], bool] | None = None) -> None:
        self.policy = policy
        self.mission = Mission()
        self.stats = ProtocolStats()
        self._send = send
        self._text = statustext
        self._home = home
        self._guided = guided
        self._set_current = set_current
        self.transfer: _Transfer | None = None
        self.int_mode = policy.request_int
        self.mission_state = mavlink.MISSION_STATE_NOT_STARTED
        self.mission_mode = 0
        self._last_upload: _Transfer | None = None
        self.write_home()

    def write_home(self) -> None:
        """ArduPilot: home (re)written as item 0 when the mission has none (boot, arming)."""
        if self.policy.home_item0 and not self.mission.of(MISSION):
            self.mission.replace(MISSION, [self._home().with_seq(0)])

    # ------------------------------------------------------------------ queries
    def count(self, mission_type: int = MISSION) -> int:
        """Items of ``mission_type`` as MISSION_COUNT reports them (home included)."""
        return len(self.mission.of(mission_type))

    def item(self, seq: int, mission_type: int = MISSION) -> MissionItem:
        """Stored item ``seq``; ArduPilot's item 0 is the current home."""
        if self.policy.home_item0 and mission_type == MISSION and seq == 0:
            return self._home().with_seq(0)
        return self.mission.of(mission_type)[seq]

    @property
    def busy(self) -> bool:
        return self.transfer is not None

    # ------------------------------------------------------------------ input
    def handle(self, msg: Any, now: float) -> bool:
        """Handle one message if it is a mission message; True when it was one."""
        mtype = msg.get_type()
        if mtype not in _MSG_TYPES:
            return False
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        getattr(self, "_on_" + mtype.lower())(msg, peer, now)
        return True

    def update(self, now: float) -> None:
        """Re-request a missing item, or give up a silent transfer."""
        t = self.transfer
        if t is None:
            return
        if now - t.last_recv > self.policy.timeout_s:
            self.transfer = None
            self.stats.timeouts += 1
            if self.policy.stateful_download:
                self._text("Operation timeout", mavlink.MAV_SEVERITY_CRITICAL)
            else:
                self._ack(t.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, t.mission_type)
            return
        if t.upload and now - t.last_sent > self.policy.retry_s:
            self._request(t, now)

    # ------------------------------------------------------------------ helpers
    def _ack(self, peer: Peer, result: int, mission_type: int) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type))

    def _stored(self, mission_type: int) -> bool:
        return mission_type in self.policy.stored_types

    def _unsupported_type(self, peer: Peer, mission_type: int, msg_type: str) -> None:
        """The answer to a MISSION_COUNT / REQUEST_LIST / CLEAR_ALL of a type not stored:
        ArduPilot's is UNSUPPORTED; PX4's (an unknown type) INVALID for a count, an empty
        count for a list request and ACCEPTED for a clear."""
        if not self.policy.stateful_download:
            self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
        elif msg_type == "MISSION_REQUEST_LIST":
            self._send(mavlink.MAVLink_mission_count_message(peer[0], peer[1], 0, mission_type))
        elif msg_type == "MISSION_CLEAR_ALL":
            self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        else:
            self._ack(peer, mavlink.MAV_MISSION_INVALID, mission_type)

    def _request(self, t: _Transfer, now: float) -> None:
        t.last_sent = now
        if self.int_mode:
            self._send(mavlink.MAVLink_mission_request_int_message(
                t.peer[0], t.peer[1], t.seq, t.mission_type))
        else:
            self._send(mavlink.MAVLink_mission_request_message(
                t.peer[0], t.peer[1], t.seq, t.mission_type))

    def _validate(self, item: MissionItem, mission_type: int) -> int:
        """MAV_MISSION_RESULT of storing ``item`` as an item of ``mission_type``."""
        if item.command not in _COMMANDS_BY_TYPE.get(mission_type, ()):
            return mavlink.MAV_MISSION_UNSUPPORTED if mission_type == MISSION else (
                mavlink.MAV_MISSION_ERROR)
        if item.command == mavlink.MAV_CMD_DO_JUMP and not (
                math.isfinite(item.param1) and math.isfinite(item.param2)):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        return mavlink.MAV_MISSION_ACCEPTED

    # ------------------------------------------------------------------ download
    def _on_mission_request_list(self, msg: Any, peer: Peer, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if not self._stored(mission_type):
            self._unsupported_type(peer, mission_type, "MISSION_REQUEST_LIST")
            return
        count = self.count(mission_type)
        t = self.transfer
        if not self.policy.stateful_download:
            if t is not None:
                self._ack(peer, mavlink.MAV_MISSION_DENIED, mission_type)
                return
        else:
            if t is not None and not t.upload and t.seq == t.count:
                self.transfer = t = None  # finished but never acknowledged
            if t is not None and not (not t.upload and t.peer == peer
                                      and t.mission_type == mission_type):
                self._text("Mission download request ignored, already active",
                           mavlink.MAV_SEVERITY_INFO)
                return
            self.transfer = _Transfer(peer, mission_type, count, upload=False,
                                      last_recv=now, last_sent=now)
        self.stats.downloads += 1
        self._send(mavlink.MAVLink_mission_count_message(peer[0], peer[1], count, mission_type))

    def _on_mission_request(self, msg: Any, peer: Peer, now: float) -> None:
        self._serve(msg, peer, now, int_form=False)

    def _on_mission_request_int(self, msg: Any, peer: Peer, now: float) -> None:
        self._serve(msg, peer, now, int_form=True)

    def _serve(self, msg: Any, peer: Peer, now: float, int_form: bool) -> None:
        mission_type = int(getattr(msg, "mission_type", MISSION))
        seq = int(msg.seq)
        if not self._stored(mission_type):
            return  # neither autopilot answers an item request of a type it lacks
        if self.policy.stateful_download:
            self._serve_px4(peer, seq, mission_type, now, int_form)
            return
        if self.transfer is not None:
            self._ack(peer, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        if not 0 <= seq < self.count(mission_type):
            self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        self._send(to_message(self.item(seq, mission_type), peer, int_form))

    def _serve_px4(self, peer: Peer, seq: int, mission_type: int, now: float,
                   int_form: bool) -> None:
        self.int_mode = int_form
        t = self.transfer
        if t is None:
            return  # PX4 silently ignores requests outside a transfer
        if t.peer != peer:
            self._text("WPM: REJ. CMD: partner id mismatch", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if t.upload:
            self._text("WPM: REJ. CMD: Busy", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if t.mission_type != mission_type:
            return
        t.last_recv = now
        if seq == t.seq and t.seq < t.count:
            t.seq += 1
        elif seq != t.seq - 1 or seq >= self.count(mission_type):
            self.transfer = None
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            self._text("WPM: REJ. CMD: Req. WP was unexpected", mavlink.MAV_SEVERITY_CRITICAL)
            return
        item = self.item(seq, mission_type)
        if mission_type == MISSION:
            item = replace(item, current=int(seq == self.mission.current))
        self._send(to_message(item, peer, int_form))

    # ------------------------------------------------------------------ upload
    def _on_mission_count(self, msg: Any, peer: Peer, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", MISSION))
        count = int(msg.count)
        if not self._stored(mission_type):
            self._unsupported_type(peer, mission_type, "MISSION_COUNT")
            return
        t = self.transfer
        if t is not None and not self._count_during_transfer(t, peer, mission_type, now):
            return
        if count > self.policy.max_items.get(mission_type, 0):
            self._ack(peer, mavlink.MAV_MISSION_NO_SPACE, mission_type)
            if not self.policy.stateful_download:
                self._text(f"Only {self.policy.max_items[mission_type]} items are supported",
                           mavlink.MAV_SEVERITY_WARNING)
            return
        if count == 0:
            self._commit(mission_type, [], 0)
            self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return
        self.transfer = _Transfer(peer, mission_type, count, upload=True, last_recv=now)
        if self.policy.write_through:
            stored = self.mission.of(mission_type)
            if len(stored) > count:
                self.mission.replace(mission_type, stored[:count], min(self.mission.current,
                                                                       count - 1))
        self._request(self.transfer, now)

    def _count_during_transfer(self, t: _Transfer, peer: Peer, mission_type: int,
                               now: float) -> bool:
        """A MISSION_COUNT while a transfer runs: True when a new upload may start."""
        if not self.policy.stateful_download:
            if not t.upload or t.peer != peer:
                self._ack(peer, mavlink.MAV_MISSION_DENIED, mission_type)
                return False
            self.transfer = None
            self.stats.cancelled += 1
            return True
        if not t.upload:
            self._text("WPM: IGN MISSION_COUNT: Busy", mavlink.MAV_SEVERITY_CRITICAL)
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return False
        if t.peer != peer:
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return False
        t.last_recv = now
        if t.seq == 0:
            self._request(t, now)  # our first request was lost: ask again
        else:
            self._text("WPM: REJ. CMD: Busy", mavlink.MAV_SEVERITY_CRITICAL)
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
        return False

    def _on_mission_write_partial_list(self, msg: Any, peer: Peer, now: float) -> None:
        """ArduPilot's ``MissionItemProtocol::handle_mission_write_partial_list``: items
        ``start_index``..``end_index`` (inclusive; ``end_index`` may be the count, to append
        one) are requested and written through; DENIED while an upload runs, ERROR for a
        range outside the mission."""
        if not self.policy.partial_write:
            return
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if not self._stored(mission_type):
            self._unsupported_type(peer, mission_type, "MISSION_WRITE_PARTIAL_LIST")
            return
        if self.transfer is not None:
            self._ack(peer, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        start, end, count = int(msg.start_index), int(msg.end_index), self.count(mission_type)
        if not (0 <= start <= count and end <= count and start <= end):
            self._text("Flight plan update rejected", mavlink.MAV_SEVERITY_WARNING)
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return
        self.transfer = _Transfer(peer, mission_type, end + 1, upload=True, seq=start,
                                  last_recv=now)
        self._request(self.transfer, now)

    def _on_mission_item(self, msg: Any, peer: Peer, now: float) -> None:
        self._take_item(msg, peer, now, int_form=False)

    def _on_mission_item_int(self, msg: Any, peer: Peer, now: float) -> None:
        self._take_item(msg, peer, now, int_form=True)

    def _take_item(self, msg: Any, peer: Peer, now: float, int_form: bool) -> None:
        mission_type = int(getattr(msg, "mission_type", MISSION))
        current = int(msg.current)
        if not self.policy.stateful_download and mission_type == MISSION and current in (
                GUIDED_GOTO, GUIDED_ALT):
            self._guided_item(msg, peer)
            return
        if self.policy.stateful_download:
            self.int_mode = int_form
        if not self._stored(mission_type):
            if not self.policy.stateful_download:
                self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self.policy.stateful_download:
            self._take_item_px4(msg, peer, mission_type, now)
        else:
            self._take_item_ardupilot(msg, peer, mission_type, now)

    def _guided_item(self, msg: Any, peer: Peer) -> None:
        try:
            item = from_message(msg)
        except ItemError as e:
            self._ack(peer, e.result, MISSION)
            return
        self.stats.guided_items += 1
        taken = self._guided is not None and self._guided(item)
        result = mavlink.MAV_MISSION_ACCEPTED if taken or item.current == GUIDED_ALT else (
            mavlink.MAV_MISSION_ERROR)
        self._ack(peer, result, MISSION)

    def _decode(self, msg: Any, mission_type: int) -> MissionItem | int:
        """The item, or the MAV_MISSION_RESULT refusing it."""
        try:
            item = from_message(msg)
        except ItemError as e:
            return e.result
        result = self._validate(item, mission_type)
        return item if result == mavlink.MAV_MISSION_ACCEPTED else result

    def _take_item_ardupilot(self, msg: Any, peer: Peer, mission_type: int,
                             now: float) -> None:
        t = self.transfer
        if t is None or not t.upload:
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return
        if int(msg.seq) != t.seq:
            self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        if peer != t.peer:
            self._ack(peer, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        if self.policy.home_item0 and mission_type == MISSION and t.seq == 0:
            self._accept(t, self._home(), now)  # item 0 is home: whatever comes, home stays
            return
        decoded = self._decode(msg, mission_type)
        if isinstance(decoded, int):
            self.transfer = None
            self.stats.refused_items += 1
            self._ack(peer, decoded, mission_type)
            return
        self._accept(t, decoded, now)

    def _take_item_px4(self, msg: Any, peer: Peer, mission_type: int, now: float) -> None:
        t = self.transfer
        if t is not None and t.peer != peer:
            self._text("REJ. MIS ITEM: partner id mismatch", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if t is None or not t.upload:
            last = self._last_upload
            if t is None and last is not None and last.peer == peer and (
                    last.seq == int(msg.seq) + 1):
                self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type)  # a repeated last
                return
            text = "IGN MISSION_ITEM: Busy" if t is not None else "IGN MISSION_ITEM: No transfer"
            self._text(text, mavlink.MAV_SEVERITY_CRITICAL)
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return
        if mission_type != t.mission_type:
            self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return
        t.last_recv = now
        if int(msg.seq) != t.seq:
            return  # PX4 ignores an item out of sequence and requests again
        decoded = self._decode(msg, mission_type)
        if isinstance(decoded, int):
            self.transfer = None
            self.stats.refused_items += 1
            if decoded != mavlink.MAV_MISSION_ERROR:
                self._text("IGN MISSION_ITEM: Invalid item", mavlink.MAV_SEVERITY_CRITICAL)
            self._ack(peer, decoded, mission_type)
            return
        self._accept(t, decoded, now)

    def _accept(self, t: _Transfer, item: MissionItem, now: float) -> None:
        item = item.with_seq(t.seq)
        if self.policy.write_through:
            self.mission.put(t.mission_type, item)
        else:
            t.items.append(item)
        if item.current == 1:
            t.current = t.seq
        t.seq += 1
        t.last_recv = now
        if t.seq < t.count:
            self._request(t, now)
            return
        self.transfer = None
        self._last_upload = t
        self.stats.uploads += 1
        if not self.policy.write_through:
            self._commit(t.mission_type, t.items, t.current)
        self._ack(t.peer, mavlink.MAV_MISSION_ACCEPTED, t.mission_type)

    def _commit(self, mission_type: int, items: list[MissionItem], current: int) -> None:
        if self.policy.home_item0 and mission_type == MISSION:
            current = max(current, 1)
        self.mission.replace(mission_type, items, current)

    # ------------------------------------------------------------------ ack, clear, current
    def _on_mission_ack(self, msg: Any, peer: Peer, now: float) -> None:
        t = self.transfer
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if t is None or t.peer != peer or t.mission_type != mission_type:
            return
        result = int(msg.type)
        if not t.upload:
            self.transfer = None  # a download ends with any answer
            return
        if not self.policy.stateful_download:
            return  # ArduPilot keeps requesting until the upload completes or times out
        t.last_recv = now
        if result == mavlink.MAV_MISSION_OPERATION_CANCELLED:
            self.transfer = None
            self.stats.cancelled += 1
        elif result == mavlink.MAV_MISSION_UNSUPPORTED:
            self.int_mode = not self.int_mode  # the peer lacks this item form: try the other
            self._request(t, now)

    def _on_mission_clear_all(self, msg: Any, peer: Peer, now: float) -> None:
        mission_type = int(getattr(msg, "mission_type", MISSION))
        types = sorted(self.policy.stored_types) if (
            self.policy.stateful_download and mission_type == ALL_TYPES) else [mission_type]
        if not all(self._stored(m) for m in types):
            self._unsupported_type(peer, mission_type, "MISSION_CLEAR_ALL")
            return
        if self.transfer is not None:
            if self.policy.stateful_download:
                self._text("WPM: IGN CLEAR CMD: Busy", mavlink.MAV_SEVERITY_CRITICAL)
            else:
                self._ack(peer, mavlink.MAV_MISSION_ERROR, mission_type)
            return
        for m in types:
            self._commit(m, [], 0)
        self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def _on_mission_set_current(self, msg: Any, peer: Peer, now: float) -> None:
        seq = int(msg.seq)
        if self.policy.stateful_download and self.transfer is not None:
            self._text("WPM: IGN WP CURR CMD: Busy", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if not self.set_current(seq):
            if self.policy.stateful_download:
                self._text("WPM: WP CURR CMD: Not in list", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if not self.policy.stateful_download:
            # ArduPilot echoes the requested sequence: some GCSs take it as the answer
            self._send(self.mission_current(seq))

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item (MISSION_SET_CURRENT,
        MAV_CMD_DO_SET_MISSION_CURRENT); False when it is not in the mission."""
        if not 0 <= seq < self.count(MISSION) or (
                self._set_current is not None and not self._set_current(seq)):
            return False
        self.mission.current = max(seq, 1) if self.policy.home_item0 else seq
        return True

    def mission_current(self, seq: int | None = None) -> Any:
        """MISSION_CURRENT (``seq``, default the current item) with :attr:`mission_state`
        (MISSION_STATE) and :attr:`mission_mode` (1 in a mission mode), for telemetry."""
        count = self.count(MISSION)
        # ArduPilot excludes home from the total; PX4 sends UINT16_MAX for no mission
        total = max(count - 1, 0) if self.policy.home_item0 else (count or 0xFFFF)
        first = 1 if self.policy.home_item0 else 0
        state = self.mission_state if count > first else mavlink.MISSION_STATE_NO_MISSION
        return mavlink.MAVLink_mission_current_message(
            self.mission.current if seq is None else seq, total, state, self.mission_mode)

