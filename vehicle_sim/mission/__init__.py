"""Missions: the MAVLink mission transfer protocol and the mission executor.

- :mod:`vehicle_sim.mission.items`: the canonical mission item and its two wire forms.
- :mod:`vehicle_sim.mission.protocol`: upload / download / clear / set-current, per flavour.
- :mod:`vehicle_sim.mission.executor`: flies the stored mission from the vehicle's state.
- :mod:`vehicle_sim.mission.service`: both behind the one facade a vehicle holds.

Neither module knows the vehicle: the protocol answers through ``send`` / ``statustext``
callables, the executor returns actions and events for a flight mode to use.
"""

from vehicle_sim.mission.executor import (
    ARDUPILOT_EXECUTION,
    PX4_EXECUTION,
    Action,
    Event,
    ExecutorPolicy,
    MissionExecutor,
    VehicleState,
    item_position,
)
from vehicle_sim.mission.items import ItemError, MissionItem, from_message, to_message
from vehicle_sim.mission.protocol import (
    ARDUPILOT_TRANSFER,
    PX4_TRANSFER,
    Mission,
    MissionProtocol,
    TransferPolicy,
)
from vehicle_sim.mission.service import MissionService, home_item

__all__ = [
    "ARDUPILOT_EXECUTION", "ARDUPILOT_TRANSFER", "PX4_EXECUTION", "PX4_TRANSFER", "Action",
    "Event", "ExecutorPolicy", "ItemError", "Mission", "MissionExecutor", "MissionItem",
    "MissionProtocol", "MissionService", "TransferPolicy", "VehicleState", "from_message",
    "home_item", "item_position", "to_message",
]
