"""Mission items: one canonical form for both wire forms (MISSION_ITEM_INT and MISSION_ITEM).

The canonical :class:`MissionItem` keeps ``x``/``y`` as the MISSION_ITEM_INT integers:
latitude/longitude in degrees * 1e7 for global frames, metres * 1e4 for local frames, and
the plain integer value (param5/param6) for other frames. ``z`` is altitude (m; AMSL,
above home or NED down as the frame says) or param7. The legacy float form converts the
way ArduPilot's ``AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

GLOBAL_FRAMES = frozenset((
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
))
RELATIVE_ALT_FRAMES = frozenset((
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
))
LOCAL_FRAMES = frozenset((mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU))

DEG_E7 = 1.0e7  # global x/y: degrees -> MISSION_ITEM_INT integer
M_E4 = 1.0e4  # local x/y: metres -> MISSION_ITEM_INT integer
_INT32 = 2**31 - 1

ITEM_MSG_TYPES = ("MISSION_ITEM", "MISSION_ITEM_INT")


class ItemError(ValueError):
    """A mission item that cannot be stored; ``result`` is the MAV_MISSION_RESULT to answer."""

    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result


@dataclass(frozen=True)
class MissionItem:
    """One mission item in MISSION_ITEM_INT terms (see the module docstring for units)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    @property
    def lat(self) -> float:
        """Latitude, deg (global frames)."""
        return self.x / DEG_E7

    @property
    def lon(self) -> float:
        """Longitude, deg (global frames)."""
        return self.y / DEG_E7

    @property
    def local_xy(self) -> tuple[float, float]:
        """x, y in metres (local frames)."""
        return self.x / M_E4, self.y / M_E4

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)


def _scale(frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return DEG_E7
    if frame in LOCAL_FRAMES:
        return M_E4
    return 1.0


def _to_int(value: float, scale: float, result: int, name: str) -> int:
    if not math.isfinite(value):
        raise ItemError(result, f"{name} is not finite")
    scaled = round(value * scale)
    if abs(scaled) > _INT32:
        raise ItemError(result, f"{name} {value} out of range")
    return scaled


def _check(item: MissionItem) -> MissionItem:
    """Refuse a position that is not one; items without a position (MAV_FRAME_MISSION)
    carry x/y/z as plain parameters, which MAVSDK, for one, leaves NaN."""
    if (item.is_global or item.frame in LOCAL_FRAMES) and not math.isfinite(item.z):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM7, "z is not finite")
    if item.is_global:
        if abs(item.x) > 90 * DEG_E7:
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM5_X, "latitude out of range")
        if abs(item.y) > 180 * DEG_E7:
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM6_Y, "longitude out of range")
    return item


def from_message(msg: Any) -> MissionItem:
    """A MISSION_ITEM or MISSION_ITEM_INT as a :class:`MissionItem`; :class:`ItemError` if bad."""
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    elif msg.frame not in GLOBAL_FRAMES and msg.frame not in LOCAL_FRAMES and not (
            math.isfinite(msg.x) and math.isfinite(msg.y)):
        x = y = 0  # a parameter-only item's unused x/y (NaN from some clients)
    else:
        scale = _scale(msg.frame)
        x = _to_int(float(msg.x), scale, mavlink.MAV_MISSION_INVALID_PARAM5_X, "x")
        y = _to_int(float(msg.y), scale, mavlink.MAV_MISSION_INVALID_PARAM6_Y, "y")
    return _check(MissionItem(
        seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
        current=int(msg.current), autocontinue=int(msg.autocontinue),
        param1=float(msg.param1), param2=float(msg.param2), param3=float(msg.param3),
        param4=float(msg.param4), x=x, y=y, z=float(msg.z),
        mission_type=int(getattr(msg, "mission_type", 0)),
    ))


def to_message(item: MissionItem, target: tuple[int, int], int_form: bool) -> Any:
    """The item as a MISSION_ITEM_INT (``int_form``) or legacy MISSION_ITEM to ``target``."""
    sysid, compid = target
    if int_form:
        return mavlink.MAVLink_mission_item_int_message(
            sysid, compid, item.seq, item.frame, item.command, item.current,
            item.autocontinue, item.param1, item.param2, item.param3, item.param4,
            item.x, item.y, item.z, item.mission_type)
    scale = _scale(item.frame)
    return mavlink.MAVLink_mission_item_message(
        sysid, compid, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        item.x / scale, item.y / scale, item.z, item.mission_type)
