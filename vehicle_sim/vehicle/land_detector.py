"""The land detector and the auto-disarm of an armed vehicle left on the ground.

Landed once the airframe has rested on the ground for :data:`GROUND_TIME` s without a
climb command; airborne again above :data:`LIFTED` m. Auto-disarm delays are the
flavour's (``DISARM_DELAY``; PX4 ``COM_DISARM_LAND`` / ``COM_DISARM_PRFLT``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vehicle_sim.vehicle.state import TAKEOFF, Target

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

GROUND_TIME = 0.5  # s resting before "landed"
CLIMB_CMD = -0.3  # m/s^2 NED: a command more upward than this is a climb, not a landing
LIFTED = -0.2  # m NED: above this the vehicle is no longer landed


class LandDetector:
    """Landed state of one vehicle; :meth:`update` runs every physics step."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.ground_time = 1.0  # s resting on the ground
        self.was_airborne = False  # flew since arming

    def armed(self) -> None:
        """The vehicle armed: a fresh flight starts."""
        self.was_airborne = False
        self.ground_time = 0.0

    def lift_off(self) -> None:
        """The vehicle leaves the ground now (takeoff, offboard climb)."""
        self.v.landed = False
        self.ground_time = 0.0

    def update(self, dt: float) -> None:
        """Advance by ``dt`` s: landed state, touchdown handling, auto-disarm."""
        v = self.v
        if v.pm.on_ground:
            self.ground_time += dt
            descending = v.cmd_acc[2] >= CLIMB_CMD or not v.armed
            if not v.landed and self.ground_time > GROUND_TIME and descending:
                v.landed = True
                self._touchdown()
        else:
            self.ground_time = 0.0
            if v.landed and v.pm.pos[2] < LIFTED:
                v.landed = False
            if not v.landed:
                self.was_airborne = True
        if v.armed and v.landed:
            limit, reason = v.flavour.auto_disarm(v.params, self.was_airborne)
            since = max(v.armed_at, v.sim_time - self.ground_time)
            if limit > 0 and v.sim_time - since > limit and v.target.kind != TAKEOFF:
                v.disarm(reason)

    def _touchdown(self) -> None:
        v = self.v
        v.target = Target()
        if not v.armed:
            return
        lands = v.flight_mode.lands()
        if lands and v.flavour.disarms_on_landing:
            v.disarm("landed")
        self.was_airborne = self.was_airborne or lands
