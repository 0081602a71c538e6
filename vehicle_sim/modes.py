"""Flight modes of the two flavours: custom_mode numbers, names, and what they do.

ArduPilot Copter: ``custom_mode`` is the mode number (GUIDED 4, LOITER 5, RTL 6, LAND 9,
BRAKE 17, ...). PX4: ``custom_mode = (main << 16) | (sub << 24)`` (OFFBOARD main 6 =
393216; HOLD = AUTO main 4, sub LOITER 3).

``behaviour`` names the flight-mode class that flies the mode
(:data:`vehicle_sim.vehicle.flight_modes.BEHAVIOURS`):
``manual`` (hold altitude, damp velocity: no RC sticks exist), ``hold`` (position hold),
``position`` (PX4 POSCTL: position hold with sticks, a level descent without them),
``guided`` (ArduPilot external targets), ``offboard`` (PX4 external setpoints),
``takeoff``, ``land``, ``rtl``, ``auto`` (fly the stored mission: ArduPilot AUTO, PX4
AUTO.MISSION).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModeSpec:
    """A flight mode: wire ``custom_mode``, display ``name``, ``behaviour``, arming allowed."""

    custom_mode: int
    name: str
    behaviour: str
    armable: bool = True


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode from main and sub mode."""
    return (main << 16) | (sub << 24)


ARDUPILOT_MODES: dict[int, ModeSpec] = {m.custom_mode: m for m in (
    ModeSpec(0, "STABILIZE", "manual"),
    ModeSpec(1, "ACRO", "manual"),
    ModeSpec(2, "ALT_HOLD", "manual"),
    ModeSpec(3, "AUTO", "auto", armable=False),  # AUTO_OPTIONS 0: arming not allowed
    ModeSpec(4, "GUIDED", "guided"),
    ModeSpec(5, "LOITER", "hold"),
    ModeSpec(6, "RTL", "rtl", armable=False),
    ModeSpec(7, "CIRCLE", "hold", armable=False),
    ModeSpec(9, "LAND", "land", armable=False),
    ModeSpec(16, "POSHOLD", "hold"),
    ModeSpec(17, "BRAKE", "hold", armable=False),
    ModeSpec(21, "SMART_RTL", "rtl", armable=False),
)}

AP_STABILIZE, AP_AUTO, AP_GUIDED, AP_LOITER, AP_RTL, AP_LAND, AP_BRAKE = 0, 3, 4, 5, 6, 9, 17

PX4_MANUAL = px4_mode(1)
PX4_ALTCTL = px4_mode(2)
PX4_POSCTL = px4_mode(3)
PX4_READY = px4_mode(4, 1)
PX4_TAKEOFF = px4_mode(4, 2)
PX4_HOLD = px4_mode(4, 3)
PX4_MISSION = px4_mode(4, 4)
PX4_RTL = px4_mode(4, 5)
PX4_LAND = px4_mode(4, 6)
PX4_ACRO = px4_mode(5)
PX4_OFFBOARD = px4_mode(6)
PX4_STABILIZED = px4_mode(7)

PX4_MODES: dict[int, ModeSpec] = {m.custom_mode: m for m in (
    ModeSpec(PX4_MANUAL, "MANUAL", "manual"),
    ModeSpec(PX4_ALTCTL, "ALTCTL", "manual"),
    ModeSpec(PX4_POSCTL, "POSCTL", "position"),
    ModeSpec(PX4_READY, "AUTO_READY", "hold"),
    ModeSpec(PX4_TAKEOFF, "AUTO_TAKEOFF", "takeoff"),
    ModeSpec(PX4_HOLD, "AUTO_LOITER", "hold"),
    ModeSpec(PX4_MISSION, "AUTO_MISSION", "auto"),
    ModeSpec(PX4_RTL, "AUTO_RTL", "rtl", armable=False),
    ModeSpec(PX4_LAND, "AUTO_LAND", "land", armable=False),
    ModeSpec(PX4_ACRO, "ACRO", "manual"),
    ModeSpec(PX4_OFFBOARD, "OFFBOARD", "offboard"),
    ModeSpec(PX4_STABILIZED, "STABILIZED", "manual"),
)}


def px4_from_set_mode(base_mode: float, main: float, sub: float) -> int | None:
    """custom_mode for MAV_CMD_DO_SET_MODE on PX4 (param1 base_mode, param2 main,
    param3 sub); None when the main mode is unknown. AUTO without sub means LOITER."""
    m = int(main)
    s = int(sub) if sub == sub else 0
    if m == 4 and s == 0:
        s = 3
    if m != 4:
        s = 0
    cm = px4_mode(m, s)
    return cm if cm in PX4_MODES else None
