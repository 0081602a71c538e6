"""pytest fixtures for protocol tests of your own MAVLink tools against vehicle-sim.

Installed as the ``vehicle_sim`` entry point of the ``pytest11`` group, so they are there
in any project that has swarm-bridge installed:

- ``mavlink_vehicle``: one running ArduPilot-flavour vehicle, a
  :class:`vehicle_sim.testing.SimVehicle` (``.connection`` = ``"udpout:127.0.0.1:<port>"``,
  ``.port``, ``.sysid``, ``.flavour``);
- ``mavlink_fleet``: a factory, ``mavlink_fleet(count=3, flavour="px4", **params)``
  returns a list of those; parameters (``MIS_TAKEOFF_ALT=5``) are set on every vehicle;
  ``boot_time=S`` keeps them unarmable for S s as the firmware boots (default 0: ready
  at once).

Each vehicle-sim process runs beside the test and is stopped when the test ends.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from vehicle_sim.testing import TEST_BOOT_TIME, SimProcess, SimVehicle

FleetFactory = Callable[..., list[SimVehicle]]


@pytest.fixture
def mavlink_fleet() -> Iterator[FleetFactory]:
    """Factory of running vehicles: ``mavlink_fleet(count=3, flavour="px4", **params)``."""
    processes: list[SimProcess] = []

    def start(count: int = 3, flavour: str = "px4", sysid_base: int = 1,
              boot_time: float = TEST_BOOT_TIME, **params: float) -> list[SimVehicle]:
        sim = SimProcess(count, flavour, sysid_base, boot_time=boot_time, **params)
        processes.append(sim)
        return sim.start()

    try:
        yield start
    finally:
        for sim in processes:
            sim.close()


@pytest.fixture
def mavlink_vehicle(mavlink_fleet: FleetFactory) -> SimVehicle:
    """One running ArduPilot-flavour vehicle (sysid 1)."""
    return mavlink_fleet(count=1, flavour="ardupilot")[0]
