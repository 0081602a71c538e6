"""The mission protocol as far as the simulator goes: an empty mission, nothing uploaded.

MISSION_REQUEST_LIST is answered with a count of 0, MISSION_CLEAR_ALL with ACCEPTED, and
an upload (MISSION_COUNT > 0) with UNSUPPORTED and a STATUSTEXT.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink


class MissionProtocol:
    """Mission protocol of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle

    def on_request_list(self, msg: Any) -> None:
        """MISSION_REQUEST_LIST: MISSION_COUNT 0."""
        self.v.telemetry.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                                0, getattr(msg, "mission_type", 0))

    def on_clear_all(self, msg: Any) -> None:
        """MISSION_CLEAR_ALL: MISSION_ACK accepted."""
        self.v.telemetry.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                              M.MAV_MISSION_ACCEPTED,
                                              getattr(msg, "mission_type", 0))

    def on_count(self, msg: Any) -> None:
        """MISSION_COUNT: 0 accepted, an upload refused."""
        result = M.MAV_MISSION_ACCEPTED if msg.count == 0 else M.MAV_MISSION_UNSUPPORTED
        if msg.count:
            self.v.telemetry.statustext("Mission upload not supported by the simulator")
        self.v.telemetry.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                              result, getattr(msg, "mission_type", 0))
