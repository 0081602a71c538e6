"""The autopilot's boot: not ready to arm for ``SIM_BOOT_TIME`` s, as the firmware.

A real autopilot refuses to arm until its estimator has converged: ArduCopter 4.7 SITL
for about 23 s after start, PX4 1.16 SIH for about 5 s (measured with the binaries in
``shared/``; see the README). Its readiness shows in what it sends, and a ground
station (or the agent) reads it there: HEARTBEAT ``system_status`` (ArduPilot
MAV_STATE_BOOT until its init ends), GPS_RAW_INT ``fix_type``, EKF_STATUS_REPORT
``flags`` (ArduPilot), SYS_STATUS sensor health with MAV_SYS_STATUS_PREARM_CHECK,
GLOBAL_POSITION_INT (ArduPilot: lat/lon 0 until the GPS; PX4: none until its global
position), STATUSTEXTs as each stage begins, and an arming request refused with the
flavour's result and text ("Arm: ..." / "Arming denied: ..."). ArduCopter also shows
the failing check as "PreArm: ..." every 30 s while disarmed.

A flavour's boot is a table of :class:`BootStage` s, each beginning at a fraction of the
boot time (times measured on the firmware, scaled by ``SIM_BOOT_TIME``). The boot runs
on simulated time; ``SIM_BOOT_TIME`` 0 is ready at once and sends no stage texts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink

GPS_NO_FIX, GPS_FIX_3D = 1, 3  # GPS_FIX_TYPE
PREARM_DISPLAY_PERIOD = 30.0  # s: ArduPilot's AP_Arming shows a failing check this often
EKF_UNINITIALISED = M.EKF_UNINITIALIZED
# ArduCopter 4.7 SITL after tilt and yaw alignment, before the GPS origin (0x00a7)
EKF_ALIGNED = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT
               | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE)
EKF_HEALTHY = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT
               | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS
               | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)


@dataclass(frozen=True)
class BootStage:
    """One stage of a boot, from ``start`` (fraction of the boot time) to the next.

    ``reason`` is the failing arming check ("" once none fails); ``position_reason`` the
    one of a mode that needs a position estimate once ``reason`` is ""; ``texts`` the
    STATUSTEXTs (INFO) sent as it begins; ``initialised`` false keeps the HEARTBEAT at
    the flavour's boot state; ``ekf_flags`` are EKF_STATUS_REPORT's; ``gps_fix`` is
    GPS_RAW_INT's fix type; ``position`` says the estimate has its global position
    (GLOBAL_POSITION_INT and LOCAL_POSITION_NED valid, AHRS and GPS healthy).
    """

    start: float
    reason: str
    texts: tuple[str, ...] = ()
    position_reason: str = ""
    initialised: bool = True
    ekf_flags: int = EKF_UNINITIALISED
    gps_fix: int = GPS_NO_FIX
    position: bool = False


# ArduCopter V4.7.0-dev SITL, --speedup 1 (s after start -> fraction of 23 s, two runs):
# init to 1.8 s ("Arm: System not initialised", MAV_STATE_BOOT), EKF3 at 3.8 s, tilt and
# yaw aligned at 5.2 s (flags 0x00a7, constant-position mode), GPS detected at 9.2 s
# (GLOBAL_POSITION_INT no longer 0), EKF origin set at 19.4 s, the pre-arm bit and arming
# in STABILIZE at 23 s -- still in constant-position mode: "EKF3 IMU0 is using GPS" and
# flags 0x033f only at 41 s, and GUIDED ("Need Position Estimate" till then) at 41-44 s.
ARDUPILOT_BOOT: tuple[BootStage, ...] = (
    BootStage(0.0, "System not initialised", initialised=False),
    BootStage(0.08, "AHRS: not using configured AHRS type",
              ("ArduPilot Ready", "AHRS: DCM active")),
    BootStage(0.165, "AHRS: EKF3 still initialising",
              ("EKF3 IMU0 initialised", "EKF3 IMU1 initialised", "AHRS: EKF3 active"),
              ekf_flags=0),
    BootStage(0.23, "Need Position Estimate",
              ("EKF3 IMU0 tilt alignment complete",
               "EKF3 IMU0 MAG0 initial yaw alignment complete"), ekf_flags=EKF_ALIGNED),
    BootStage(0.40, "AHRS: waiting for home", ("GPS 1: detected u-blox",),
              ekf_flags=EKF_ALIGNED, gps_fix=GPS_FIX_3D, position=True),
    BootStage(0.84, "Gyros inconsistent", ("EKF3 IMU0 origin set", "EKF3 IMU1 origin set"),
              ekf_flags=EKF_ALIGNED, gps_fix=GPS_FIX_3D, position=True),
    BootStage(1.0, "", ekf_flags=EKF_ALIGNED, gps_fix=GPS_FIX_3D, position=True,
              position_reason="Need Position Estimate"),
    BootStage(1.8, "", ("EKF3 IMU0 is using GPS", "EKF3 IMU1 is using GPS"),
              ekf_flags=EKF_HEALTHY, gps_fix=GPS_FIX_3D, position=True),
)

# PX4 v1.16 SIH (s after start -> fraction of 5 s): GPS 3-D fix from 1.3 s, heartbeat at
# 2.1 s (MAV_STATE_UNINIT), GLOBAL_POSITION_INT from 3.3 s, the pre-arm bit and arming at
# 5.1 s; every arming request before it is refused "Arming denied: Resolve system health
# failures first" (TEMPORARILY_REJECTED).
PX4_BOOT: tuple[BootStage, ...] = (
    BootStage(0.0, "Resolve system health failures first", initialised=False,
              gps_fix=GPS_FIX_3D),
    BootStage(0.65, "Resolve system health failures first", ekf_flags=EKF_HEALTHY,
              gps_fix=GPS_FIX_3D, position=True),
    BootStage(1.0, "", ekf_flags=EKF_HEALTHY, gps_fix=GPS_FIX_3D, position=True),
)


class Boot:
    """The boot of one vehicle; :meth:`update` runs every physics step until it ends.

    Stages starting at a fraction >= 1 come after the vehicle is armable (ArduCopter's
    EKF starts using the GPS later); the last stage is the state for good.
    """

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.stages = vehicle.flavour.boot_stages
        self.stage = self.stages[0]
        self.done = False
        self._index = 0
        self._last_display = 0.0  # sim s of the last "PreArm:" display

    @property
    def duration(self) -> float:
        """The boot time, s (SIM_BOOT_TIME): armable from then on."""
        return max(self.v.params["SIM_BOOT_TIME"], 0.0)

    def current(self) -> BootStage:
        """The stage now (the last one once the boot is over, or without a boot)."""
        if self.done or self.v.params["SIM_BOOT_TIME"] <= 0.0:
            return self.stages[-1]
        return self.stage

    def reason(self, needs_position: bool = False) -> str | None:
        """The failing boot check's STATUSTEXT for an arming request (in a mode that
        ``needs_position``: one that flies to positions), or None."""
        if self.done:
            return None
        stage = self.stage
        reason = stage.reason if self.v.sim_time < self.duration else ""
        if not reason and needs_position:
            reason = stage.position_reason
        return self.v.flavour.boot_refusal_text(reason) if reason else None

    def update(self) -> None:
        """Advance the stages to the simulated time: send each new stage's texts, end the
        ArduPilot init (a mode set during it is replaced by the initial mode), show the
        failing check every :data:`PREARM_DISPLAY_PERIOD` s."""
        if self.done:
            return
        v = self.v
        duration = self.duration
        t = v.sim_time
        stages = self.stages
        if duration <= 0.0:
            self.done = True
            self.stage = stages[-1]
            return
        while self._index + 1 < len(stages) and t >= stages[self._index + 1].start * duration:
            self._index += 1
            self._begin(stages[self._index])
        if self._index + 1 == len(stages) and t >= duration:
            self.done = True
            return
        prefix = v.flavour.prearm_display_text
        if prefix and self.stage.reason and not v.armed \
                and t - self._last_display >= PREARM_DISPLAY_PERIOD:
            self._last_display = t
            v.telemetry.statustext(prefix + self.stage.reason, M.MAV_SEVERITY_CRITICAL)

    def _begin(self, stage: BootStage) -> None:
        v = self.v
        was = self.stage
        self.stage = stage
        for text in stage.texts:
            v.telemetry.statustext(text, M.MAV_SEVERITY_INFO)
        if v.flavour.init_resets_mode and stage.initialised and not was.initialised \
                and v.mode != v.flavour.initial_mode and not v.armed:
            v.set_mode(v.flavour.initial_mode)
