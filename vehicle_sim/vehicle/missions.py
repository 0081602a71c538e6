"""Missions of one vehicle: the mission messages, MISSION_CURRENT, the guided goto.

The protocol and the executor live in :mod:`vehicle_sim.mission`; this part connects
them to the vehicle: every mission message goes to :meth:`Missions.on_message`, the
mission flight mode (:class:`~vehicle_sim.vehicle.flight_modes.Auto`) flies
:attr:`Missions.service`, and ArduPilot's guided goto (MISSION_ITEM ``current`` 2, the
altitude change ``current`` 3) becomes a GUIDED position target.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission import MissionItem, MissionService, VehicleState, item_position
from vehicle_sim.mission.protocol import GUIDED_ALT
from vehicle_sim.vehicle.setpoints import MASK_POSITION
from vehicle_sim.vehicle.state import POSITION, Target

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink
MESSAGE_IDS = (
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
    M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_REQUEST,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, M.MAVLINK_MSG_ID_MISSION_ITEM,
    M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ACK,
    M.MAVLINK_MSG_ID_MISSION_SET_CURRENT, M.MAVLINK_MSG_ID_MISSION_WRITE_PARTIAL_LIST,
)
MIN_GOTO_HEIGHT = 0.5  # m above home: the lowest guided-goto target
MAX_GOTO_DISTANCE = 1.0e6  # m from home: farther guided-goto targets are refused


class Missions:
    """Mission part of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.service = MissionService(
            vehicle.flavour.name, lambda: vehicle.home,
            lambda msg: vehicle.telemetry.mav.send(msg),
            lambda text, severity: vehicle.telemetry.statustext(text, severity),
            guided=self.guided_item, disarm=vehicle.disarm)

    def on_message(self, msg: Any) -> None:
        """Any mission message (upload, download, clear, ack, set current, guided item)."""
        self.service.handle(msg, self.v.now)

    @property
    def busy(self) -> bool:
        """A mission transfer is under way (:meth:`update` has re-requests and timeouts)."""
        return self.service.busy

    def update(self, now: float) -> None:
        """Re-requests and timeouts of a transfer under way."""
        self.service.update(now)

    def state(self) -> VehicleState:
        """What the executor reads: the estimated NED position, velocity, flags."""
        v = self.v
        return VehicleState(v.estimated_position(), v.velocity_ned, v.armed, v.landed)

    def send_mission_current(self) -> None:
        """MISSION_CURRENT (the telemetry encoder)."""
        self.v.telemetry.mav.send(self.service.mission_current())

    def guided_item(self, item: MissionItem) -> bool:
        """ArduPilot's guided goto (``current`` 2) or altitude change (3), taken in GUIDED
        only, as ``Copter::handle_guided_request``; True when taken."""
        v = self.v
        if not v.flight_mode.takes_guided_items:
            return False
        here = v.position_ned
        if item.current == GUIDED_ALT:
            base = v.target.pos if v.target.kind == POSITION and v.target.pos else v.hold_target
            tgt = [base[0], base[1], item_position(item, v.home, here)[2]]
        else:
            tgt = list(item_position(item, v.home, here, zero_is_here=True))
        if max(abs(x) for x in tgt) > MAX_GOTO_DISTANCE:
            return False
        tgt[2] = min(tgt[2], -MIN_GOTO_HEIGHT)
        v.target = Target(POSITION, tgt, stamp=v.now, type_mask=MASK_POSITION)
        return True
