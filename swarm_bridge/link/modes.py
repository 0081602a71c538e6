"""Autopilot flavours and flight-mode names <-> HEARTBEAT.custom_mode (DESIGN section 5).

- ArduPilot Copter: ``custom_mode`` is the mode number (GUIDED 4, LOITER 5, RTL 6,
  LAND 9, BRAKE 17, ...), the table pymavlink ships as ``mode_mapping_acm``.
- PX4: ``custom_mode = main << 16 | sub << 24`` (OFFBOARD = main 6 = 393216; HOLD is
  AUTO.LOITER = main 4, sub 3). ``MAV_CMD_DO_SET_MODE`` takes param1 =
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.
"""

from __future__ import annotations

import functools

from pymavlink import mavutil

ARDUPILOT = "ardupilot"
PX4 = "px4"
UNKNOWN = "unknown"

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
CUSTOM_MODE_ENABLED = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

ARDUPILOT_COPTER_MODES: dict[str, int] = {
    name: number for number, name in mavutil.mode_mapping_acm.items()
}
ARDUPILOT_GUIDED = 4

# PX4 main modes and AUTO sub-modes (px4_custom_mode.h).
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "READY": (4, 1),
    "TAKEOFF": (4, 2),
    "HOLD": (4, 3),
    "MISSION": (4, 4),
    "RTL": (4, 5),
    "LAND": (4, 6),
    "FOLLOWME": (4, 8),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
PX4_ALIASES = {"LOITER": "HOLD", "AUTO.LOITER": "HOLD", "AUTO.LAND": "LAND",
               "AUTO.RTL": "RTL", "AUTO.TAKEOFF": "TAKEOFF", "AUTO.MISSION": "MISSION"}


def flavour_of(autopilot: int) -> str:
    """Flavour name from HEARTBEAT.autopilot: 3 -> ``ardupilot``, 12 -> ``px4``."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPILOT
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4
    return UNKNOWN


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 HEARTBEAT.custom_mode of a main mode and sub-mode."""
    return (main << 16) | (sub << 24)


@functools.lru_cache(maxsize=1024)
def mode_name(flavour: str, custom_mode: int) -> str:
    """Human mode name of a HEARTBEAT.custom_mode for the flavour (``Mode(<n>)`` if unknown;
    cached: an agent reads it at every tick)."""
    if flavour == PX4:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or m != PX4_MAIN_AUTO):
                return name
        return f"Mode({custom_mode})"
    for name, number in ARDUPILOT_COPTER_MODES.items():
        if number == custom_mode:
            return name
    return f"Mode({custom_mode})"


def set_mode_params(flavour: str, name: str) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for a mode name.

    Raises
    ------
    ValueError
        When the flavour has no mode of that name.
    """
    key = name.upper()
    if flavour == PX4:
        key = PX4_ALIASES.get(key, key)
        if key not in PX4_MODES:
            raise ValueError(f"PX4 has no mode {name!r}; known: {', '.join(PX4_MODES)}")
        main, sub = PX4_MODES[key]
        return float(CUSTOM_MODE_ENABLED), float(main), float(sub)
    if flavour == ARDUPILOT:
        if key not in ARDUPILOT_COPTER_MODES:
            raise ValueError(f"ArduPilot Copter has no mode {name!r}; known: "
                             + ", ".join(ARDUPILOT_COPTER_MODES))
        return float(CUSTOM_MODE_ENABLED), float(ARDUPILOT_COPTER_MODES[key]), 0.0
    raise ValueError(f"cannot set mode {name!r} on an autopilot of unknown flavour")


def is_control_mode(flavour: str, custom_mode: int) -> bool:
    """Whether custom_mode is the mode in which the agent commands: GUIDED / OFFBOARD."""
    if flavour == ARDUPILOT:
        return custom_mode == ARDUPILOT_GUIDED
    if flavour == PX4:
        return ((custom_mode >> 16) & 0xFF) == PX4_MAIN_OFFBOARD
    return False


def control_mode_name(flavour: str) -> str:
    """The mode the agent takes control in: GUIDED (ArduPilot) or OFFBOARD (PX4)."""
    return "OFFBOARD" if flavour == PX4 else "GUIDED"
