"""MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN as each autopilot answers it.

- ArduPilot (``GCS_MAVLINK::handle_preflight_reboot``): refused with FAILED while armed;
  param1 must be 1 (reboot) or 3 (reboot into the bootloader), anything else is
  UNSUPPORTED; otherwise the ACK (ACCEPTED) goes out first and the board restarts about
  200 ms later.
- PX4 (commander, ``VEHICLE_CMD_PREFLIGHT_REBOOT_SHUTDOWN``): param1 0 does nothing and is
  ACCEPTED; 1 and 3 reboot while disarmed (ACCEPTED, the restart 400 ms later); anything
  else, or armed, is DENIED (2, shutdown, too: a simulator has no power control).

A simulator has no bootloader: 3 restarts like 1. The restart itself is
:meth:`~vehicle_sim.vehicle.core.Vehicle.reboot`; a test that needs a vehicle to reboot in
flight (a brown-out or a watchdog reset, which no command can do) calls it directly
(:meth:`vehicle_sim.fleet.Fleet.reboot`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.vehicle.flavour import ARDUPILOT

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink
REBOOT, REBOOT_TO_BOOTLOADER = 1.0, 3.0  # param1 values that restart the autopilot
ARDUPILOT_REBOOT_DELAY = 0.2  # s from the ACK to the restart (hal.scheduler->delay(200))
PX4_REBOOT_DELAY = 0.4  # s (px4_reboot_request(..., 400_ms))


def answer_reboot(v: Vehicle, param1: float) -> int:
    """The MAV_RESULT of MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with ``param1``; an accepted
    reboot is scheduled on ``v`` (:meth:`Vehicle.schedule_reboot`)."""
    restart = param1 in (REBOOT, REBOOT_TO_BOOTLOADER)
    if v.flavour.name == ARDUPILOT:
        if v.armed:
            return M.MAV_RESULT_FAILED
        if not restart:
            return M.MAV_RESULT_UNSUPPORTED
        v.schedule_reboot(ARDUPILOT_REBOOT_DELAY)
        return M.MAV_RESULT_ACCEPTED
    if param1 == 0.0:
        return M.MAV_RESULT_ACCEPTED
    if not restart or v.armed:
        return M.MAV_RESULT_DENIED
    v.schedule_reboot(PX4_REBOOT_DELAY)
    return M.MAV_RESULT_ACCEPTED
