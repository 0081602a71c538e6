"""The high-rate telemetry of the vehicles in a :class:`~vehicle_sim.batch.SteadyFlight`,
packed for all of them at once.

ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED and GLOBAL_POSITION_INT are most of
what a vehicle streams (PX4's onboard link: 100, 50, 30 and 50 Hz of its 231 messages a
second; the agent's GLOBAL_POSITION_INT on both autopilots). While a vehicle flies in the
arrays, its encoders of these messages (:data:`~vehicle_sim.vehicle.telemetry.ARRAY_ENCODED`)
take its payload from :meth:`ArrayTelemetry.payload`: the first request of a message after
a physics step (:meth:`ArrayTelemetry.new_state`) packs that message for every row from
the arrays' state (:class:`TelemetryRows`; numpy, one set of operations for all
vehicles), later requests slice their row. Each vehicle still frames its own row (its
time_boot_ms, sequence and signing: :meth:`mavsign.framing.FrameWriter.payload_sender`)
when its stream is due, so every schedule and every byte around the payload stay the
vehicle's own.

The values are those of :class:`~vehicle_sim.vehicle.telemetry.Telemetry`'s encoders from
the same state (NED m, m/s, rad; degE7 and mm for GLOBAL_POSITION_INT), computed by the
same formulas in the same order; numpy's sine, arctangent and hypot may differ from
``math``'s in the last bit of a double, which moves a float32 or a rounded integer field by
one unit in rare ties.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.physics import GRAVITY
from vehicle_sim.vehicle.geodesy import LocalToGeodeticArrays
from vehicle_sim.vehicle.state import Home
from vehicle_sim.vehicle.telemetry import ARRAY_ENCODED

M = mavlink
Rows3 = tuple[np.ndarray, np.ndarray, np.ndarray]
_GLOBAL_POSITION = np.dtype([("lat", "<i4"), ("lon", "<i4"), ("alt", "<i4"),
                             ("relative_alt", "<i4"), ("vx", "<i2"), ("vy", "<i2"),
                             ("vz", "<i2"), ("hdg", "<u2")])
"""GLOBAL_POSITION_INT's payload after time_boot_ms, wire order."""
_FLOATS = {M.MAVLINK_MSG_ID_ATTITUDE: 6, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 11,
           M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 6}
"""float32 fields after time_boot_ms (ATTITUDE_QUATERNION with its repr_offset_q)."""
SIZES = {**{mid: 4 * n for mid, n in _FLOATS.items()},
         M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _GLOBAL_POSITION.itemsize}
"""Bytes of each message's payload after its time_boot_ms (uint32, the first field)."""
VELOCITY_MAX = 32767  # cm/s: GLOBAL_POSITION_INT's int16 velocities are clamped here


class TelemetryRows(NamedTuple):
    """The rows of the arrays' state the telemetry reads, element ``k`` = vehicle ``k``
    (views, updated in place by every step): NED m, m/s, m/s^2, rad, rad/s."""

    pos: Rows3
    """True position (from home)."""
    gps_offset: Rows3
    """The GPS error: the estimate is ``pos + gps_offset``."""
    vel: Rows3
    acc: Rows3
    """The achieved acceleration."""
    yaw: np.ndarray
    yaw_rate: np.ndarray


class ArrayTelemetry:
    """The payloads of :data:`ARRAY_ENCODED` for every row of the arrays ``rows`` of the
    vehicles whose homes are ``homes`` (row ``k`` = ``homes[k]``)."""

    def __init__(self, homes: Sequence[Home], rows: TelemetryRows) -> None:
        self.rows = rows
        self._n = len(homes)
        self._geodetic = LocalToGeodeticArrays(np.array([h.lat for h in homes]),
                                               np.array([h.lon for h in homes]),
                                               np.array([h.alt for h in homes]))
        self._home_alt = np.array([h.alt for h in homes])
        self._builders: dict[int, Callable[[], bytes]] = {
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
        }
        if set(self._builders) != ARRAY_ENCODED:
            raise ValueError("the array encoders differ from telemetry.ARRAY_ENCODED")
        self._packed: dict[int, bytes] = {}  # of the state since the last new_state
        self._angles: tuple[np.ndarray, np.ndarray] | None = None
        self.packs = 0
        """Messages packed for all rows so far (each once per step at most)."""

    def new_state(self) -> None:
        """The arrays' state changed (a step): payloads are packed again when asked for."""
        self._packed = {}
        self._angles = None

    def payload(self, msg_id: int, k: int) -> bytes:
        """Row ``k``'s payload of ``msg_id`` after its time_boot_ms (full length, wire
        order), from the arrays' state since the last :meth:`new_state`."""
        packed = self._packed.get(msg_id)
        if packed is None:
            with np.errstate(all="ignore"):  # (rows outside the arrays hold anything)
                packed = self._packed[msg_id] = self._builders[msg_id]()
            self.packs += 1
        size = SIZES[msg_id]
        return packed[k * size:(k + 1) * size]

    def _roll_pitch(self) -> tuple[np.ndarray, np.ndarray]:
        """(roll, pitch) rad of every row: :meth:`PointMass.attitude`."""
        if self._angles is None:
            r = self.rows
            yaw = r.yaw
            c, s = np.cos(yaw), np.sin(yaw)
            ax, ay, az = r.acc
            fwd = c * ax + s * ay
            right = -s * ax + c * ay
            thrust = np.maximum(GRAVITY - az, 0.1)
            self._angles = (np.arctan2(right, thrust), -np.arctan2(fwd, thrust))
        return self._angles

    def _floats(self, msg_id: int) -> np.ndarray:
        return np.zeros((_FLOATS[msg_id], self._n), dtype="<f4")

    def _attitude(self) -> bytes:
        """ATTITUDE: roll, pitch, yaw (rad), rates (rad/s: yaw only)."""
        out = self._floats(M.MAVLINK_MSG_ID_ATTITUDE)
        out[0], out[1] = self._roll_pitch()
        out[2] = self.rows.yaw
        out[5] = self.rows.yaw_rate
        return out.T.tobytes()

    def _attitude_quaternion(self) -> bytes:
        """ATTITUDE_QUATERNION: (w, x, y, z) of the same attitude, rates (rad/s)."""
        roll, pitch = self._roll_pitch()
        yaw = self.rows.yaw
        cr, sr = np.cos(roll / 2), np.sin(roll / 2)
        cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
        cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
        out = self._floats(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
        out[0] = cr * cp * cy + sr * sp * sy
        out[1] = sr * cp * cy - cr * sp * sy
        out[2] = cr * sp * cy + sr * cp * sy
        out[3] = cr * cp * sy - sr * sp * cy
        out[6] = self.rows.yaw_rate
        return out.T.tobytes()

    def _estimated_position(self) -> Rows3:
        """The estimate (true + GPS error), NED m: :meth:`Vehicle.estimated_position`."""
        (px, py, pz), (ox, oy, oz) = self.rows.pos, self.rows.gps_offset
        return px + ox, py + oy, pz + oz

    def _local_position_ned(self) -> bytes:
        """LOCAL_POSITION_NED: the estimate (m) and velocity (m/s), NED from home."""
        out = self._floats(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
        out[0], out[1], out[2] = self._estimated_position()
        out[3], out[4], out[5] = self.rows.vel
        return out.T.tobytes()

    def _global_position_int(self) -> bytes:
        """GLOBAL_POSITION_INT: lat/lon degE7, alt AMSL and above home mm, v cm/s, hdg cdeg."""
        lat, lon, alt = self._geodetic(*self._estimated_position())
        out = np.zeros(self._n, dtype=_GLOBAL_POSITION)
        out["lat"] = np.rint(lat * 1e7)
        out["lon"] = np.rint(lon * 1e7)
        out["alt"] = np.rint(alt * 1000)
        out["relative_alt"] = np.rint((alt - self._home_alt) * 1000)
        for name, v in zip(("vx", "vy", "vz"), self.rows.vel, strict=True):
            out[name] = np.rint(np.clip(v * 100, -VELOCITY_MAX, VELOCITY_MAX))
        out["hdg"] = (np.degrees(self.rows.yaw) % 360.0 * 100).astype(np.int64) % 36000
        return out.tobytes()
