"""Failsafes: GCS heartbeat loss and PX4's offboard-signal loss, with action maps.

The parameters that choose an action are integers whose meaning each autopilot defines;
the maps below turn them into a :class:`FailsafeAction` (PX4 ``NAV_DLL_ACT`` and
``COM_OBL_RC_ACT``, ArduPilot ``FS_GCS_ENABLE``). PX4's "Position" offboard-loss action
switches to POSCTL, as PX4 1.16 does with or without RC (1.17 carries out NAV_RCL_ACT
instead when there is no manual control); without a manual control signal POSCTL then
descends level at MPC_LAND_SPEED and lands (``flight_modes.Position``), as the real
PX4 1.16 SIH does. "Altitude" and "Manual" hold position here.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle


class FailsafeAction(enum.Enum):
    """What a failsafe does."""

    HOLD = "hold"
    POSITION = "position"  # the flavour's position-control stick mode (PX4 POSCTL)
    RTL = "rtl"
    LAND = "land"
    TERMINATE = "terminate"
    DISARM = "disarm"


A = FailsafeAction
# PX4 NAV_DLL_ACT: 1 Hold, 2 RTL, 3 Land, 5 Terminate, 6 Disarm (others: Hold)
PX4_LINK_LOSS_ACTIONS = {1: A.HOLD, 2: A.RTL, 3: A.LAND, 5: A.TERMINATE, 6: A.DISARM}
# PX4 COM_OBL_RC_ACT: 0 Position, 3 RTL, 4 Land, 6 Terminate, 7 Lockdown (1, 2, 5: Hold)
PX4_OFFBOARD_LOSS_ACTIONS = {0: A.POSITION, 3: A.RTL, 4: A.LAND, 6: A.TERMINATE,
                             7: A.DISARM}
# ArduPilot FS_GCS_ENABLE: 1-3 RTL (no SmartRTL path here), 4-5 Land
AP_GCS_ACTIONS = {1: A.RTL, 2: A.RTL, 3: A.RTL, 4: A.LAND, 5: A.LAND}


class Failsafes:
    """Failsafe state of one vehicle; :meth:`check` runs every physics step."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.gcs_last_hb = -1.0  # s on the vehicle clock; < 0: no GCS heard yet
        self.gcs_failsafe = False
        self.offboard_failsafe = False

    @property
    def active(self) -> bool:
        """True while a failsafe is in force (HEARTBEAT system_status CRITICAL)."""
        return self.gcs_failsafe or self.offboard_failsafe

    def gcs_heartbeat(self, now: float) -> None:
        """A GCS HEARTBEAT arrived; clears the GCS failsafe."""
        self.gcs_last_hb = now
        if self.gcs_failsafe:
            self.gcs_failsafe = False
            self.v.telemetry.statustext("GCS Failsafe Cleared", mavlink.MAV_SEVERITY_CRITICAL)

    def check(self, now: float) -> None:
        """Trigger what is due at ``now`` (s); clear the offboard failsafe once the
        signal is back or the vehicle is disarmed (as PX4's commander does)."""
        v = self.v
        if self.offboard_failsafe and (v.offboard_signal_ok() or not v.armed):
            self.offboard_failsafe = False
        if v.armed and v.flight_mode.needs_offboard_signal and not v.offboard_signal_ok():
            self.offboard_failsafe = True
            v.telemetry.statustext("Failsafe: offboard signal lost",
                                   mavlink.MAV_SEVERITY_CRITICAL)
            self.execute(v.flavour.offboard_loss_action(v.params), "offboard loss")
        if self.gcs_last_hb < 0 or self.gcs_failsafe or not v.armed:
            return
        act, timeout = v.gcs_failsafe_setting
        if act == 0 or now - self.gcs_last_hb <= timeout:
            return
        self.gcs_failsafe = True
        v.telemetry.statustext(v.flavour.gcs_failsafe_text, mavlink.MAV_SEVERITY_CRITICAL)
        self.execute(v.flavour.gcs_loss_action(act, v.landed), "GCS failsafe")

    def execute(self, action: FailsafeAction, why: str) -> None:
        """Carry out ``action``; ``why`` names the failsafe in the disarm STATUSTEXT."""
        v = self.v
        f = v.flavour
        if action is A.RTL:
            v.set_mode(f.rtl_mode)
        elif action is A.LAND:
            v.set_mode(f.land_mode)
        elif action is A.HOLD:
            v.set_mode(f.hold_mode)
        elif action is A.POSITION:
            v.set_mode(f.position_mode)
        else:
            if not v.landed:
                v.set_mode(f.hold_mode)
                v.telemetry.statustext("Failsafe: motors off", mavlink.MAV_SEVERITY_EMERGENCY)
            v.disarm(why)
