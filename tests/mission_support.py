"""Helpers of the mission tests: a protocol under test with a recording wire."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission import MissionItem, MissionProtocol, TransferPolicy

HOME = MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                   x=-353632610, y=1491652300, z=584.0)
GCS = (255, 190)
OTHER = (254, 190)


class _Wire:
    """pymavlink packer/parser pair: messages arrive with a real header (source ids)."""

    def __init__(self, src: tuple[int, int]) -> None:
        self.out = bytearray()
        self.packer = mavlink.MAVLink(self, srcSystem=src[0], srcComponent=src[1])
        self.parser = mavlink.MAVLink(None)

    def write(self, buf: bytes) -> None:
        self.out += buf

    def carry(self, msg: Any) -> Any:
        self.packer.send(msg)
        data, self.out = bytes(self.out), bytearray()
        return self.parser.parse_char(data)


@dataclass
class Harness:
    """A :class:`MissionProtocol` with what it sent and said recorded."""

    policy: TransferPolicy
    guided_ok: bool = True
    sent: list[Any] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    guided: list[MissionItem] = field(default_factory=list)
    now: float = 0.0

    def __post_init__(self) -> None:
        self.proto = MissionProtocol(self.policy, self.sent.append,
                                     lambda text, severity: self.texts.append(text),
                                     lambda: HOME, guided=self._guided)
        self._wires = {GCS: _Wire(GCS), OTHER: _Wire(OTHER)}

    def _guided(self, item: MissionItem) -> bool:
        self.guided.append(item)
        return self.guided_ok

    def feed(self, msg: Any, peer: tuple[int, int] = GCS) -> list[Any]:
        """Deliver ``msg`` from ``peer``; the messages sent in reply."""
        before = len(self.sent)
        self.proto.handle(self._wires[peer].carry(msg), self.now)
        return self.sent[before:]

    def tick(self, seconds: float) -> list[Any]:
        before = len(self.sent)
        self.now += seconds
        self.proto.update(self.now)
        return self.sent[before:]


def wp(seq: int, lat: float = -35.36, lon: float = 149.17, alt: float = 10.0,
       command: int = mavlink.MAV_CMD_NAV_WAYPOINT, p1: float = 0.0, p2: float = 0.0,
       target: tuple[int, int] = (1, 1), mission_type: int = 0, current: int = 0) -> Any:
    """A MISSION_ITEM_INT in the relative-altitude frame."""
    return mavlink.MAVLink_mission_item_int_message(
        target[0], target[1], seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command,
        current, 1, p1, p2, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), alt, mission_type)


def count(n: int, mission_type: int = 0) -> Any:
    return mavlink.MAVLink_mission_count_message(1, 1, n, mission_type)


def request(seq: int, int_form: bool = True, mission_type: int = 0) -> Any:
    cls = (mavlink.MAVLink_mission_request_int_message if int_form
           else mavlink.MAVLink_mission_request_message)
    return cls(1, 1, seq, mission_type)


def request_list(mission_type: int = 0) -> Any:
    return mavlink.MAVLink_mission_request_list_message(1, 1, mission_type)


def ack(result: int, mission_type: int = 0) -> Any:
    return mavlink.MAVLink_mission_ack_message(1, 1, result, mission_type)


def types(msgs: list[Any]) -> list[str]:
    return [m.get_type() for m in msgs]


def upload(h: Harness, items: list[Any], peer: tuple[int, int] = GCS) -> list[Any]:
    """Answer every request of an upload of ``items``; all replies."""
    replies = h.feed(count(len(items), items[0].mission_type if items else 0), peer)
    out = list(replies)
    while replies and replies[-1].get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
        replies = h.feed(items[replies[-1].seq], peer)
        out += replies
    return out
