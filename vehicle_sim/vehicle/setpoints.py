"""Setpoint decoding: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT into a :class:`Target`.

``type_mask`` bits say which fields to ignore (MAVLink POSITION_TARGET_TYPEMASK). A
setpoint with a non-finite or huge value, or a combination the autopilot does not
support, is refused and counted; a frame it does not take is ignored. Which setpoints
act when, and what a refusal does, is the flavour's policy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.vehicle.state import (
    ACCELERATION,
    MAX_SANE_ACC,
    MAX_SANE_POS,
    MAX_SANE_VEL,
    NO_TARGET,
    POSITION,
    POSITION_VELOCITY,
    TAKEOFF,
    VELOCITY,
    YAW_ONLY,
    Target,
    wrap_pi,
)

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink

# POSITION_TARGET_TYPEMASK bits
POS_IGNORE = 0x7  # X, Y, Z
VEL_IGNORE = 0x38  # VX, VY, VZ
ACC_IGNORE = 0x1C0  # AX, AY, AZ
FORCE = 0x200  # acceleration fields are a force
YAW_IGNORE = 0x400
YAW_RATE_IGNORE = 0x800
# whole masks the vehicle itself uses for the targets it makes
MASK_POSITION = 0xDF8  # position only
MASK_VELOCITY = 0xDC7  # velocity only

BODY_FRAMES = frozenset({M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED})
OFFSET_FRAMES = frozenset({M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                           M.MAV_FRAME_BODY_OFFSET_NED})
AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
RELATIVE_ALT_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})

Vec3 = tuple[float, float, float]
LOCAL_FIELDS = ("time_boot_ms", "target_system", "target_component", "coordinate_frame",
                "type_mask", "x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw",
                "yaw_rate")
"""SET_POSITION_TARGET_LOCAL_NED's fields in pymavlink's ``fieldnames`` order."""
GLOBAL_FIELDS = ("time_boot_ms", "target_system", "target_component", "coordinate_frame",
                 "type_mask", "lat_int", "lon_int", "alt", "vx", "vy", "vz", "afx", "afy",
                 "afz", "yaw", "yaw_rate")
"""SET_POSITION_TARGET_GLOBAL_INT's fields in pymavlink's ``fieldnames`` order."""


def _sane(u: Vec3, limit: float) -> bool:
    """Every component of ``u`` is finite and within ``limit`` (NaN fails the comparison)."""
    return abs(u[0]) <= limit and abs(u[1]) <= limit and abs(u[2]) <= limit


def _as_list(u: Vec3) -> list[float]:
    """``u`` as a new list (a vector in a frame that needs no rotation)."""
    return [u[0], u[1], u[2]]


def _body_to_ned(yaw: float) -> Callable[[Vec3], list[float]]:
    """The rotation of a body-frame vector of a vehicle heading ``yaw`` rad into NED."""
    c, s = math.cos(yaw), math.sin(yaw)

    def rot(u: Vec3) -> list[float]:
        return [c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]]

    return rot


class SetpointDecoder:
    """Turns setpoint messages into the vehicle's :attr:`Vehicle.target`."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle

    def _in_setpoint_mode(self) -> bool:
        mode = self.v.flavour.setpoint_mode
        return mode is None or self.v.mode == mode

    def _stop(self) -> None:
        v = self.v
        v.target = Target(POSITION, v.control.stopping_point(), stamp=v.sim_time,
                          type_mask=MASK_POSITION)

    def refuse(self, text: str) -> None:
        """Count a refused setpoint, say why (rate-limited), stop if the flavour does."""
        v = self.v
        v.stats.setpoints_rejected += 1
        v.telemetry.statustext(text, M.MAV_SEVERITY_WARNING, key="sp", min_interval=1.0)
        if v.flavour.invalid_setpoint_stops and self._in_setpoint_mode() and not v.landed:
            # ArduPilot: "input is not valid so stop" (guided init: hold here)
            self._stop()

    def on_local(self, msg: Any) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (NED m, m/s, m/s^2; yaw rad, yaw rate rad/s)."""
        self._local(msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z),
                    (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)

    def on_local_fields(self, f: tuple[Any, ...]) -> None:
        """:meth:`on_local` of the message's field values in ``fieldnames`` order
        (:data:`LOCAL_FIELDS`)."""
        self._local(f[3], f[4], f[5:8], f[8:11], f[11:14], f[14], f[15])

    def _local(self, frame: int, tm: int, pos: Vec3, vel: Vec3, acc: Vec3, yaw: float,
               yaw_rate: float) -> None:
        v = self.v
        if not self._in_setpoint_mode():
            v.stats.setpoints_ignored += 1
            return
        if frame not in v.flavour.local_frames:
            v.stats.setpoints_ignored += 1
            if v.flavour.invalid_setpoint_stops and not v.landed:
                self._stop()
            return
        self.take(tm, pos, vel, acc, yaw, yaw_rate, frame in BODY_FRAMES, frame in OFFSET_FRAMES,
                  frame)

    def on_global(self, msg: Any) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (degE7, m in the frame's altitude reference)."""
        self._global(msg.coordinate_frame, msg.type_mask, msg.lat_int, msg.lon_int, msg.alt,
                     (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw,
                     msg.yaw_rate)

    def on_global_fields(self, f: tuple[Any, ...]) -> None:
        """:meth:`on_global` of the message's field values in ``fieldnames`` order
        (:data:`GLOBAL_FIELDS`)."""
        self._global(f[3], f[4], f[5], f[6], f[7], f[8:11], f[11:14], f[14], f[15])

    def _global(self, frame: int, tm: int, lat_int: int, lon_int: int, alt: float, vel: Vec3,
                acc: Vec3, yaw: float, yaw_rate: float) -> None:
        v = self.v
        if not self._in_setpoint_mode():
            v.stats.setpoints_ignored += 1
            return
        pos = (0.0, 0.0, 0.0)
        if not tm & POS_IGNORE:
            lat, lon = lat_int / 1e7, lon_int / 1e7
            if abs(lat) > 90 or abs(lon) > 180 or not math.isfinite(alt):
                self.refuse("Setpoint refused: bad location")
                return
            if frame in RELATIVE_ALT_FRAMES:
                alt = v.home.alt + alt
            elif frame not in AMSL_FRAMES:
                v.stats.setpoints_ignored += 1
                return
            pos = v.home.to_ned(lat, lon, alt)
        self.take(tm, pos, vel, acc, yaw, yaw_rate, False, False, M.MAV_FRAME_LOCAL_NED)

    def take(self, tm: int, pos: Vec3, vel: Vec3, acc: Vec3, yaw: float, yaw_rate: float,
             body: bool, offset: bool, frame: int) -> None:
        """Validate one decoded setpoint against the flavour and store it."""
        v = self.v
        f = v.flavour
        use_pos = not tm & POS_IGNORE
        use_vel = not tm & VEL_IGNORE
        use_acc = not tm & ACC_IGNORE
        if tm & FORCE and use_acc:
            v.stats.setpoints_ignored += 1
            if f.refuses_force:
                self.refuse("Setpoint refused: force not supported")
            return
        if use_pos and use_acc and not use_vel and not f.supports_pos_accel:
            self.refuse("Setpoint refused: unsupported type_mask")
            return
        if not (use_pos or use_vel or use_acc) and tm & YAW_IGNORE and tm & YAW_RATE_IGNORE:
            v.stats.setpoints_ignored += 1
            return
        if ((use_pos and not _sane(pos, MAX_SANE_POS)) or (use_vel and not _sane(vel, MAX_SANE_VEL))
                or (use_acc and not _sane(acc, MAX_SANE_ACC))):
            self.refuse("Setpoint refused: non-finite or huge value")
            return
        use_yaw = not tm & YAW_IGNORE
        use_yaw_rate = not tm & YAW_RATE_IGNORE
        if (use_yaw and not math.isfinite(yaw)) or (use_yaw_rate and not math.isfinite(yaw_rate)):
            self.refuse("Setpoint refused: non-finite yaw")
            return
        if f.setpoint_is_offboard_signal:
            v.sp_last = v.now  # every valid setpoint is offboard signal, whatever the mode
        elif f.setpoints_ignored_on_ground and (v.landed or not v.armed):
            v.stats.setpoints_ignored += 1
            return
        rot = _body_to_ned(v.pm.yaw) if body else _as_list
        p = rot(pos) if use_pos else None
        if p is not None and offset:
            cur = v.estimated_position()
            p = [p[0] + cur[0], p[1] + cur[1], p[2] + cur[2]]
        kind = (POSITION_VELOCITY if use_pos and use_vel else VELOCITY if use_vel else
                ACCELERATION if use_acc and not use_pos else POSITION if use_pos else YAW_ONLY)
        self._store(kind, p, vel, acc, use_vel, use_acc, tm, frame, yaw, yaw_rate,
                    use_yaw, use_yaw_rate, rot)
        v.stats.setpoints_accepted += 1

    def _store(self, kind: str, p: list[float] | None, vel: Vec3, acc: Vec3, use_vel: bool,
               use_acc: bool, tm: int, frame: int, yaw: float, yaw_rate: float, use_yaw: bool,
               use_yaw_rate: bool, rot: Callable[[Vec3], list[float]]) -> None:
        v = self.v
        t = v.target
        prev_kind = t.kind
        nt = Target(kind, p, rot(vel) if use_vel else [0.0, 0.0, 0.0],
                    rot(acc) if use_acc else [0.0, 0.0, 0.0], stamp=v.sim_time, type_mask=tm,
                    frame=frame)
        if use_yaw:
            nt.yaw = wrap_pi(yaw + (v.pm.yaw if frame in BODY_FRAMES else 0.0))
        if use_yaw_rate:
            nt.yaw_rate = yaw_rate
        if kind == ACCELERATION and v.flavour.integrates_accel:
            # Copter integrates acceleration into its position and velocity targets
            if prev_kind == ACCELERATION and t.pos is not None:
                nt.pos = t.pos
                nt.vel = t.vel
            else:
                nt.pos = list(v.pm.pos)
                nt.vel = list(v.pm.vel)
        if kind == YAW_ONLY:
            nt.kind = prev_kind if prev_kind not in (NO_TARGET, TAKEOFF) else POSITION
            nt.pos = t.pos if t.pos is not None else list(v.pm.pos)
            nt.vel, nt.acc = t.vel, t.acc
        v.target = nt
