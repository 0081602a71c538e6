"""vehicle_sim: simulated ArduPilot Copter / PX4 multirotors that speak MAVLink over UDP.

Independent of ``swarm_bridge``: clients reach it only through MAVLink. In-process use::

    from vehicle_sim import Fleet, FleetConfig
    with Fleet(FleetConfig(count=3, base_port=15000, flavour="px4")) as fleet:
        ...  # connect pymavlink to udpout:127.0.0.1:15000..15002
"""

from vehicle_sim.fleet import DEFAULT_HOME, Fleet, FleetConfig, TlogWriter
from vehicle_sim.vehicle import ARDUPILOT, FLAVOURS, PX4, Home, Vehicle, VehicleStats

__all__ = ["ARDUPILOT", "DEFAULT_HOME", "FLAVOURS", "PX4", "Fleet", "FleetConfig", "Home",
           "TlogWriter", "Vehicle", "VehicleStats"]
