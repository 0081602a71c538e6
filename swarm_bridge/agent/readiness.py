"""Is the autopilot ready to arm? What it reports, read the way a ground station reads it.

- SYS_STATUS: the pre-arm check bit MAV_SYS_STATUS_PREARM_CHECK, healthy once the
  autopilot's own arming checks pass (ArduPilot and PX4 both report it);
- EKF_STATUS_REPORT (ArduPilot): attitude, horizontal velocity and an absolute horizontal
  position (or its prediction, before arming), not in constant-position mode;
- GPS_RAW_INT: a 3-D fix (fix_type >= 3);
- STATUSTEXT: the autopilot's own words for a refusal ("PreArm: ...", "Arm: ...";
  PX4 "Preflight Fail: ...", "Arming denied: ...").

A signal the autopilot never sent does not block: only what it says is not ready is.
"""

from __future__ import annotations

from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link.health import VehicleHealth

PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
EKF_NEEDED = mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ
EKF_POSITION = mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_PRED_POS_HORIZ_ABS
EKF_BAD = mavlink.EKF_CONST_POS_MODE | mavlink.EKF_UNINITIALIZED
GPS_3D_FIX = 3
REFUSAL_PREFIXES = ("PreArm:", "Arm:", "Preflight Fail", "Preflight fail", "Arming denied")
"""STATUSTEXT beginnings that give a reason the autopilot does not arm."""


def not_ready(health: VehicleHealth) -> list[str]:
    """What the autopilot reports as not ready to arm (empty: nothing reported against)."""
    missing = []
    if health.sensors_enabled is not None and health.sensors_enabled & PREARM \
            and not (health.sensors_health or 0) & PREARM:
        missing.append("pre-arm checks failing (SYS_STATUS)")
    flags = health.ekf_flags
    if flags is not None and (flags & EKF_NEEDED != EKF_NEEDED or not flags & EKF_POSITION
                              or flags & EKF_BAD):
        missing.append(f"EKF not ready (EKF_STATUS_REPORT flags {flags:#06x})")
    if health.gps_fix_type is not None and health.gps_fix_type < GPS_3D_FIX:
        missing.append(f"GPS fix type {health.gps_fix_type} (a 3-D fix is needed)")
    return missing


def refusal_reason(statustext: Iterable[str]) -> str | None:
    """The newest STATUSTEXT that says why the autopilot refuses to arm, if any."""
    for text in reversed(list(statustext)):
        if text.startswith(REFUSAL_PREFIXES):
            return text
    return None
