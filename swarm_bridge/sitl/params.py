"""The ``[sitl]`` section: how ``swarm-bridge sitl`` wires a simulated swarm on one machine.

``vehicle_params`` are checked for their NAME=VALUE form here; whether each NAME is a
parameter of the simulated vehicle is asked of ``vehicle-sim`` itself at launch
(:func:`swarm_bridge.sitl.vehicle_params.check_vehicle_params`), since swarm_bridge never
imports vehicle_sim.
"""

from __future__ import annotations

from typing import Annotated

from swarm_bridge.section import Section, check, one_of, positive

VEHICLE_PARAM = r"^\s*[A-Za-z][A-Za-z0-9_]*\s*=\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d{1,2})?\s*$"
"""NAME=VALUE with a finite decimal VALUE (vehicle-sim --param)."""

SitlFlavour = one_of("ardupilot", "px4", "mixed")
SitlVehicles = one_of("sim", "arducopter", "px4")


class SitlConfig(Section):
    """Vehicles (simulated or firmware), flavour, worker processes, take-off deadline, tlogs
    and vehicle parameters."""

    # sim: vehicle-sim; arducopter / px4: one real firmware process per vehicle
    vehicles: SitlVehicles = "sim"
    # the firmware executable for arducopter / px4 ("": $SWARM_BRIDGE_<KIND>, else shared/)
    firmware: str = ""
    flavour: SitlFlavour = "ardupilot"  # vehicle-sim's flavour: ardupilot, px4, or mixed
    # agent worker processes; 0 = one per CPU core
    workers: Annotated[int, check("an integer >= 0", ge=0)] = 0
    # s: time for every vehicle to be airborne and ready
    takeoff_timeout: Annotated[float, positive("a time > 0 s")] = 90.0
    tlogs: bool = True  # write one tlog per vehicle
    # s a simulated vehicle boots before it can arm (vehicle-sim --boot-time); 0 = at once,
    # for a quick start; the firmware's own boot is about 23 s (ArduCopter) / 5 s (PX4)
    boot_time: Annotated[float, check("a time >= 0 s", ge=0)] = 0.0
    # NAME=VALUE parameters set on every vehicle at boot, e.g. "SIM_DRAG=0" (vehicle-sim's
    # or the firmware's own parameter names)
    vehicle_params: tuple[Annotated[str, check(
        "a list of NAME=VALUE strings with finite values", pattern=VEHICLE_PARAM)], ...] = ()
    # Zenoh endpoint of the swarm's router to join (no router of its own, wait for the
    # swarm's start); "" = fly alone. The endpoint grammar is checked by the loader.
    join: str = ""
    # sysid of the first vehicle (K, K+1, ...)
    sysid_base: Annotated[int, check("a MAVLink sysid 1..255", ge=1, le=255)] = 1
