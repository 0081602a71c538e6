"""One simulated multirotor, split the way ArduCopter and PX4 are.

- :mod:`.core` -- :class:`Vehicle`, which only composes the parts below;
- :mod:`.endpoint` -- UDP peers, parsing, the receive filter and dispatch;
- :mod:`.streams` -- default stream sets and the stream scheduler;
- :mod:`.telemetry` -- one encoder per outgoing message, STATUSTEXT;
- :mod:`.commands` -- COMMAND_LONG / COMMAND_INT and the MAV_CMD table;
- :mod:`.messages`, :mod:`.parameters`, :mod:`.missions` -- the other incoming messages;
- :mod:`.setpoints` -- SET_POSITION_TARGET decoding and type-mask constants;
- :mod:`.flight_modes` -- one class per flight mode (enter / run / exit);
- :mod:`.control` -- position, landing, takeoff and yaw controllers;
- :mod:`.failsafe`, :mod:`.land_detector` -- failsafes and the land detector;
- :mod:`.signing` -- MAVLink 2 signing and SETUP_SIGNING, as each autopilot does them;
- :mod:`.flavour` -- ArduPilot and PX4 policy as data and a few methods.
"""

from vehicle_sim.vehicle.core import Vehicle
from vehicle_sim.vehicle.endpoint import VehicleStats
from vehicle_sim.vehicle.flavour import ARDUPILOT, FLAVOURS, PX4, Flavour, flavour_named
from vehicle_sim.vehicle.state import Home, Target
from vehicle_sim.vehicle.streams import AP_STREAM_GROUPS, PX4_DEFAULT_RATES

__all__ = ["AP_STREAM_GROUPS", "ARDUPILOT", "FLAVOURS", "PX4", "PX4_DEFAULT_RATES", "Flavour",
           "Home", "Target", "Vehicle", "VehicleStats", "flavour_named"]
