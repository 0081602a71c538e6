"""Parameter tables of the two flavours and the PARAM_VALUE encodings.

Each flavour has a table of :class:`ParamSpec` (name, MAVLink type, default, unit,
description). Names, types and defaults follow the real autopilots; ``SIM_*`` entries
are the simulator's own physical parameters (ArduPilot SITL names its own the same way).

Encoding on the wire (MAVLink parameter protocol):

- ArduPilot uses C-cast encoding: ``param_value`` is the value converted to float.
- PX4 uses byte-wise encoding: an INT32 value travels as the float whose bytes are the
  int32's little-endian bytes (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32

_INT_RANGES = {
    INT8: (-(2**7), 2**7 - 1),
    INT16: (-(2**15), 2**15 - 1),
    INT32: (-(2**31), 2**31 - 1),
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``name`` (<= 16 chars), MAV_PARAM_TYPE, default, unit, meaning."""

    name: str
    ptype: int
    default: float
    unit: str = ""
    doc: str = ""


def _stream_params() -> list[ParamSpec]:
    # Copter's compiled-in SRx_ defaults are 0: a GCS asks with REQUEST_DATA_STREAM.
    names = ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION",
             "EXTRA1", "EXTRA2", "EXTRA3", "PARAMS", "ADSB")
    return [ParamSpec(f"SR0_{n}", INT16, 0, "Hz", f"stream rate of the {n} group")
            for n in names]


ARDUPILOT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", INT16, 1, "", "MAVLink system id of this vehicle"),
    ParamSpec("SYSID_MYGCS", INT16, 255, "", "system id of the GCS (GCS failsafe source)"),
    ParamSpec("FRAME_CLASS", INT8, 1, "", "1 = quad"),
    ParamSpec("GUID_OPTIONS", INT32, 0, "",
              "bitmask; 16 = do not stabilise position XY, 32 = do not stabilise velocity XY"),
    ParamSpec("GUID_TIMEOUT", REAL32, 3.0, "s",
              "guided velocity/acceleration target timeout; targets zeroed after it"),
    ParamSpec("FS_GCS_ENABLE", INT8, 0, "",
              "GCS failsafe: 0 off, 1 RTL, 2 continue/RTL, 3 SmartRTL/RTL, "
              "4 SmartRTL/LAND, 5 LAND"),
    ParamSpec("FS_GCS_TIMEOUT", REAL32, 5.0, "s", "GCS heartbeat loss time"),
    ParamSpec("ANGLE_MAX", INT16, 3000, "cdeg", "maximum lean angle"),
    ParamSpec("WPNAV_SPEED", REAL32, 1000.0, "cm/s", "horizontal speed limit"),
    ParamSpec("WPNAV_SPEED_UP", REAL32, 250.0, "cm/s", "climb speed limit"),
    ParamSpec("WPNAV_SPEED_DN", REAL32, 150.0, "cm/s", "descent speed limit"),
    ParamSpec("WPNAV_ACCEL", REAL32, 250.0, "cm/s/s", "horizontal acceleration of the navigator"),
    ParamSpec("PILOT_TKOFF_ALT", REAL32, 0.0, "cm", "pilot takeoff altitude (unused by GCS)"),
    ParamSpec("LAND_SPEED", INT16, 50, "cm/s", "final descent speed"),
    ParamSpec("RTL_ALT", INT16, 1500, "cm", "RTL return altitude above home"),
    ParamSpec("DISARM_DELAY", INT8, 10, "s", "auto-disarm delay when landed and armed"),
    ParamSpec("ARMING_CHECK", INT32, 1, "", "arming checks bitmask (1 = all)"),
    ParamSpec("FLTMODE_CH", INT8, 5, "", "RC channel of the flight-mode switch (0 = none)"),
    *(ParamSpec(f"FLTMODE{k}", INT8, 0, "", f"flight mode of switch position {k}")
      for k in range(1, 7)),
    ParamSpec("RC_OVERRIDE_TIME", REAL32, 3.0, "s",
              "RC_CHANNELS_OVERRIDE timeout (0 = never, < 0 = override disabled)"),
    ParamSpec("BATT_CAPACITY", INT32, 5000, "mAh", "battery capacity"),
    ParamSpec("SIM_ACC_TC", REAL32, 0.15, "s", "first-order acceleration response time constant"),
    ParamSpec("SIM_DRAG", REAL32, 0.1, "1/s",
              "linear air drag coefficient (fitted to ArduCopter SITL, bench firmware)"),
    ParamSpec("SIM_AIN_TC", REAL32, 0.45, "s",
              "lag of a GUIDED acceleration target before attitude control (fitted)"),
    ParamSpec("SIM_AIN_JERK", REAL32, 0.0, "m/s^3",
              "jerk limit of a GUIDED acceleration target (0 = none)"),
    ParamSpec("SIM_SPEED_MAX", REAL32, 25.0, "m/s", "physical speed limit"),
    ParamSpec("SIM_BOOT_TIME", REAL32, 23.0, "s",
              "boot: not armable for this long after start (ArduCopter SITL: 23-24 s)"),
    *_stream_params(),
)

PX4_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("MAV_SYS_ID", INT32, 1, "", "MAVLink system id of this vehicle"),
    ParamSpec("MAV_COMP_ID", INT32, 1, "", "MAVLink component id"),
    ParamSpec("MAV_TYPE", INT32, 2, "", "2 = quadrotor"),
    ParamSpec("MAV_0_MODE", INT32, 2, "",
              "the link's stream set: 0 normal (a ground station's), 2 onboard (the SITL's "
              "offboard/API link, default)"),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, "m", "takeoff altitude above home"),
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, "s", "offboard setpoint loss timeout"),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0, "",
              "offboard loss action: 0 Position, 1 Altitude, 2 Manual, 3 RTL, 4 Land, "
              "5 Hold, 6 Terminate, 7 Lockdown (1-2 hold here; 0 without sticks descends)"),
    ParamSpec("NAV_DLL_ACT", INT32, 0, "",
              "GCS link loss action: 0 off, 1 Hold, 2 RTL, 3 Land, 5 Terminate, 6 Disarm"),
    ParamSpec("COM_DL_LOSS_T", INT32, 10, "s", "GCS link loss timeout"),
    ParamSpec("COM_DISARM_LAND", REAL32, 2.0, "s", "auto-disarm delay after landing"),
    ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, "s", "auto-disarm delay if no takeoff"),
    ParamSpec("MPC_TILTMAX_AIR", REAL32, 45.0, "deg", "maximum tilt"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 12.0, "m/s", "horizontal speed limit"),
    ParamSpec("MPC_XY_CRUISE", REAL32, 5.0, "m/s", "cruise speed of auto modes"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, "m/s", "climb speed limit"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.5, "m/s", "descent speed limit"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, "m/s", "takeoff climb speed"),
    ParamSpec("MPC_TKO_RAMP_T", REAL32, 3.0, "s", "take-off ramp of the climb speed limit"),
    ParamSpec("COM_SPOOLUP_TIME", REAL32, 1.0, "s", "motor spool-up after arming, no thrust"),
    ParamSpec("MPC_ACC_HOR", REAL32, 3.0, "m/s^2", "horizontal acceleration of auto modes"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, "m/s", "landing descent speed"),
    ParamSpec("MPC_XY_P", REAL32, 0.95, "1/s", "horizontal position P gain"),
    ParamSpec("MPC_XY_VEL_P_ACC", REAL32, 1.8, "1/s", "horizontal velocity P gain"),
    ParamSpec("MPC_XY_VEL_I_ACC", REAL32, 0.4, "1/s^2", "horizontal velocity I gain"),
    ParamSpec("MPC_Z_P", REAL32, 1.0, "1/s", "vertical position P gain"),
    ParamSpec("MPC_Z_VEL_P_ACC", REAL32, 4.0, "1/s", "vertical velocity P gain"),
    ParamSpec("MPC_Z_VEL_I_ACC", REAL32, 2.0, "1/s^2", "vertical velocity I gain"),
    ParamSpec("RTL_RETURN_ALT", REAL32, 60.0, "m", "RTL return altitude above home"),
    ParamSpec("COM_RC_OVERRIDE", INT32, 1, "",
              "stick override of: 1 auto modes, 2 offboard (bitmask) -> POSCTL"),
    ParamSpec("COM_RC_STICK_OV", REAL32, 30.0, "%", "stick deflection that overrides"),
    ParamSpec("COM_RC_LOSS_T", REAL32, 0.5, "s",
              "manual control loss timeout (MANUAL_CONTROL / RC_CHANNELS_OVERRIDE)"),
    ParamSpec("BAT1_CAPACITY", REAL32, 5000.0, "mAh", "battery capacity"),
    ParamSpec("SIM_ACC_TC", REAL32, 0.15, "s", "first-order acceleration response time constant"),
    ParamSpec("SIM_DRAG", REAL32, 1.0, "1/s",
              "linear air drag coefficient (SIH: SIH_KDV 1 N/(m/s) on 1 kg; fitted)"),
    ParamSpec("SIM_AIN_TC", REAL32, 0.45, "s",
              "lag of an acceleration-only OFFBOARD setpoint (open loop; fitted)"),
    ParamSpec("SIM_AIN_JERK", REAL32, 0.0, "m/s^3",
              "jerk limit of an acceleration-only setpoint (0 = none, as PX4)"),
    ParamSpec("SIM_SPEED_MAX", REAL32, 25.0, "m/s", "physical speed limit"),
    ParamSpec("SIM_BOOT_TIME", REAL32, 5.0, "s",
              "boot: not armable for this long after start (PX4 SIH: 5 s)"),
)


def is_int_type(ptype: int) -> bool:
    """True for the integer MAV_PARAM_TYPEs."""
    return ptype != REAL32 and ptype != mavlink.MAV_PARAM_TYPE_REAL64


class ParamTable:
    """The parameter table of one vehicle: ordered, typed, with flavour encoding.

    Values are held as Python floats (integers stored exactly). ``bytewise`` selects
    PX4's byte-wise encoding of integer parameters on the wire.
    """

    def __init__(self, specs: tuple[ParamSpec, ...], bytewise: bool) -> None:
        self._specs = list(specs)
        self._index = {s.name: i for i, s in enumerate(self._specs)}
        self._values = [float(s.default) for s in self._specs]
        self.bytewise = bytewise

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(self._specs)

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def index(self, name: str) -> int:
        """Position of ``name`` in the table (PARAM_VALUE.param_index)."""
        return self._index[name]

    def spec(self, i: int) -> ParamSpec:
        """The spec at position ``i``."""
        return self._specs[i]

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` (rounded and clamped for integers); returns the stored value.

        Raises ``KeyError`` for unknown names and ``ValueError`` for non-finite values.
        """
        i = self._index[name]
        if not math.isfinite(value):
            raise ValueError(f"{name}: non-finite value {value!r}")
        spec = self._specs[i]
        if is_int_type(spec.ptype):
            lo, hi = _INT_RANGES.get(spec.ptype, _INT_RANGES[INT32])
            value = float(min(max(round(value), lo), hi))
        else:
            value = float(struct.unpack("<f", struct.pack("<f", value))[0]) if abs(value) < 3e38 \
                else math.copysign(3e38, value)
        self._values[i] = value
        return value

    def encode(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) for PARAM_VALUE, in the flavour's encoding."""
        i = self._index[name]
        spec = self._specs[i]
        value = self._values[i]
        if self.bytewise and is_int_type(spec.ptype):
            return struct.unpack("<f", struct.pack("<i", int(value)))[0], spec.ptype
        return value, spec.ptype

    def decode(self, name: str, wire_value: float, wire_type: int) -> float:
        """The numeric value a PARAM_SET carries for ``name`` in the flavour's encoding."""
        spec = self._specs[self._index[name]]
        if self.bytewise and is_int_type(spec.ptype) and is_int_type(wire_type):
            raw = struct.pack("<f", wire_value)
            if wire_type == INT8:
                return float(struct.unpack("<b", raw[:1])[0])
            if wire_type == INT16:
                return float(struct.unpack("<h", raw[:2])[0])
            if wire_type == mavlink.MAV_PARAM_TYPE_UINT8:
                return float(raw[0])
            return float(struct.unpack("<i", raw)[0])
        return float(wire_value)
