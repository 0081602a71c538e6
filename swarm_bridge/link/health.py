"""What the autopilot says about its own readiness, as received (raw MAVLink fields)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass
class VehicleHealth:
    """The latest SYS_STATUS sensor bitmasks, EKF_STATUS_REPORT flags and GPS_RAW_INT fix
    type (None until the message was heard)."""

    sensors_enabled: int | None = None
    """SYS_STATUS.onboard_control_sensors_enabled (MAV_SYS_STATUS_SENSOR bits)."""
    sensors_health: int | None = None
    """SYS_STATUS.onboard_control_sensors_health."""
    ekf_flags: int | None = None
    """EKF_STATUS_REPORT.flags (EKF_STATUS_FLAGS; ArduPilot)."""
    gps_fix_type: int | None = None
    """GPS_RAW_INT.fix_type (GPS_FIX_TYPE: 3 = 3-D fix)."""

    def update(self, kind: str, msg: Any) -> None:
        """Take the fields of a SYS_STATUS, EKF_STATUS_REPORT or GPS_RAW_INT message."""
        if kind == "SYS_STATUS":
            self.sensors_enabled = int(msg.onboard_control_sensors_enabled)
            self.sensors_health = int(msg.onboard_control_sensors_health)
        elif kind == "EKF_STATUS_REPORT":
            self.ekf_flags = int(msg.flags)
        elif kind == "GPS_RAW_INT":
            self.gps_fix_type = int(msg.fix_type)


HEALTH_MESSAGES = frozenset({"SYS_STATUS", "EKF_STATUS_REPORT", "GPS_RAW_INT"})
"""The message types :meth:`VehicleHealth.update` reads."""
