"""Telemetry encoders: one method per outgoing message, and STATUSTEXT.

Each ``send_*`` packs one message from the vehicle's state through the endpoint's
frame writer (:mod:`mavsign.framing`; STATUSTEXT and COMMAND_ACK through pymavlink's
encoder). :attr:`Telemetry.senders` (message id -> encoder) is what the stream scheduler
and MAV_CMD_REQUEST_MESSAGE use; adding a message is one method and one table entry.
Units are those of the MAVLink definitions (given per method).

While the fleet's arrays hold the vehicle's flight state (``vehicle.batch``, a
:class:`~vehicle_sim.batch.SteadyFlight`), a sender of :data:`ARRAY_ENCODED` frames the
vehicle's row of the payload the arrays packed for every vehicle at once
(:mod:`vehicle_sim.batch_telemetry`), and any other sender that reads the flight state
(all but :data:`STATE_FREE`) first has the vehicle's objects written from the arrays
(:meth:`SteadyFlight.refresh`): they are written only when an encoder reads them.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavsign.framing import FrameWriter
from vehicle_sim.physics import clamp
from vehicle_sim.vehicle.boot import GPS_FIX_3D
from vehicle_sim.vehicle.flavour import LOW_BATTERY_SOC
from vehicle_sim.vehicle.geodesy import LocalToGeodetic
from vehicle_sim.vehicle.rc import RSSI_UNKNOWN, UNUSED
from vehicle_sim.vehicle.state import TAKEOFF

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
)
CPU_LOAD = 150  # SYS_STATUS.load, per mille
GPS_EPH, GPS_EPV = 80, 120  # cm
GPS_SATELLITES = 10
COURSE_UNKNOWN = 65535
UINT16_UNKNOWN = 65535  # GPS_RAW_INT eph / epv unknown
MIN_COURSE_SPEED = 0.2  # m/s: below it GPS_RAW_INT gives no course
BATTERY_TEMPERATURE = 2500  # cdegC
CELL_UNUSED = 65535
USB_VENDOR, USB_PRODUCT = 0x1209, 0x5741
UID_BASE = 0x5357000000000000  # AUTOPILOT_VERSION.uid = UID_BASE + sysid
STATUSTEXT_LEN = 50
EKF_VARIANCE = 0.02  # of a healthy EKF (the real ones report 0..1, < 0.5 good)
ARRAY_ENCODED = frozenset({M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                           M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                           M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT})
"""The messages whose payloads the fleet's arrays pack for the vehicles they hold (their
first field is time_boot_ms, each vehicle's own)."""
STATE_FREE = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                        M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                        M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, M.MAVLINK_MSG_ID_RC_CHANNELS,
                        M.MAVLINK_MSG_ID_MISSION_CURRENT})
"""The messages whose encoders read none of the state the fleet's arrays hold (mode, arming,
boot stage, landed state, home, RC, mission, clock): sent without writing the vehicle's
objects from the arrays first."""
_U32 = struct.Struct("<I").pack


class Telemetry:
    """The encoders of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.mav = vehicle.endpoint.mav
        self.frames = vehicle.endpoint.frames
        self._statustext_last: dict[str, float] = {}
        h = vehicle.home
        self._to_geodetic = LocalToGeodetic(h.lat, h.lon, h.alt)
        self.senders: dict[int, Callable[[], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.send_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.send_sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.send_system_time,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.send_gps_raw_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self.send_attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.send_attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.send_local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.send_global_position_int,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.send_gps_global_origin,
            M.MAVLINK_MSG_ID_VFR_HUD: self.send_vfr_hud,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.send_position_target_local_ned,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.send_battery_status,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.send_autopilot_version,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.send_home_position,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.send_extended_sys_state,
            M.MAVLINK_MSG_ID_RC_CHANNELS: self.send_rc_channels,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: vehicle.missions.send_mission_current,
        }
        if vehicle.flavour.sends_ekf_status:
            self.senders[M.MAVLINK_MSG_ID_EKF_STATUS_REPORT] = self.send_ekf_status_report
        payload_frames = FrameWriter(self.mav, vehicle.endpoint.emit)
        for mid, send in self.senders.items():
            if mid in ARRAY_ENCODED:
                self.senders[mid] = self._from_arrays(mid, send, payload_frames)
            elif mid not in STATE_FREE:
                self.senders[mid] = self._refreshed(send)

    def _refreshed(self, send: Callable[[], None]) -> Callable[[], None]:
        """``send`` reading the vehicle's objects written from the arrays first."""
        v = self.v

        def refreshed() -> None:
            if v.batch is not None:
                v.batch.refresh(v)
            send()

        return refreshed

    def _from_arrays(self, msg_id: int, send: Callable[[], None],
                     payload_frames: FrameWriter) -> Callable[[], None]:
        """``send``, or the vehicle's row of the arrays' payload of ``msg_id`` while they
        hold the vehicle, framed with its time_boot_ms."""
        v = self.v
        send_payload = payload_frames.payload_sender(M.mavlink_map[msg_id])

        def from_arrays() -> None:
            batch = v.batch
            if batch is None:
                send()
            else:
                send_payload(_U32(int((v.now - v.boot) * 1000.0) & 0xFFFFFFFF)
                             + batch.telemetry.payload(msg_id, v.batch_row))

        return from_arrays

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_WARNING,
                   key: str | None = None, min_interval: float = 0.0) -> None:
        """Send STATUSTEXT (<= 50 chars); ``key``/``min_interval`` rate-limit repeats (s)."""
        if key is not None:
            now = self.v.now
            if now - self._statustext_last.get(key, -1e9) < min_interval:
                return
            self._statustext_last[key] = now
        self.mav.statustext_send(severity, text.encode()[:STATUSTEXT_LEN])

    def ack(self, msg: Any, command: int, result: int) -> None:
        """COMMAND_ACK of ``command`` to the sender of ``msg``."""
        self.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                  msg.get_srcComponent())

    def _geodetic(self) -> tuple[float, float, float]:
        return self._to_geodetic(*self.v.estimated_position())

    def send_heartbeat(self) -> None:
        """HEARTBEAT: quadrotor, flavour autopilot, true mode and armed flags."""
        v = self.v
        base = v.flight_mode.base_flags
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if v.failsafes.active:
            state = M.MAV_STATE_CRITICAL
        elif v.boot_state.done or v.boot_state.current().initialised:
            state = v.flavour.system_state(v.armed, v.landed)
        else:
            state = v.flavour.boot_mav_state
        self.frames.heartbeat_send(M.MAV_TYPE_QUADROTOR, v.flavour.autopilot, base,
                                   v.flight_mode.custom_mode, state)

    def sensor_health(self) -> int:
        """SYS_STATUS onboard_control_sensors_health: every sensor healthy, except the
        AHRS and GPS until the position estimate is good, the battery when low, and
        MAV_SYS_STATUS_PREARM_CHECK while an arming check fails."""
        v = self.v
        health = SENSORS
        if not v.position_estimate_ok():
            health &= ~(M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_GPS)
        if v.battery.soc <= LOW_BATTERY_SOC:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        if not v.armed and v.prearm_failure() is not None:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        return health

    def send_sys_status(self) -> None:
        """SYS_STATUS: sensors present / enabled / healthy (see :meth:`sensor_health`),
        battery voltage (mV), current (cA), remaining (%)."""
        b = self.v.battery
        self.frames.sys_status_send(SENSORS, SENSORS, self.sensor_health(), CPU_LOAD,
                                    int(b.voltage * 1000), int(b.current * 100),
                                    round(b.soc * 100), 0, 0, 0, 0, 0, 0)

    def send_system_time(self) -> None:
        """SYSTEM_TIME: Unix time (µs) and boot time (ms)."""
        self.frames.system_time_send(int(time.time() * 1e6), self.v.time_boot_ms())

    def send_global_position_int(self) -> None:
        """GLOBAL_POSITION_INT: lat/lon degE7, alt AMSL mm, relative_alt mm, v cm/s NED.

        Before the boot's global position: ArduPilot sends zeros, PX4 nothing."""
        v = self.v
        if not v.boot_state.done and not v.position_estimate_ok():
            if v.flavour.zeroes_unknown_position:
                self.frames.global_position_int_send(v.time_boot_ms(), 0, 0, 0, 0, 0, 0, 0, 0)
            return
        lat, lon, alt = self._geodetic()
        vel = v.pm.vel
        hdg = int(math.degrees(v.pm.yaw) % 360.0 * 100) % 36000
        self.frames.global_position_int_send(
            v.time_boot_ms(), round(lat * 1e7), round(lon * 1e7),
            round(alt * 1000), round((alt - v.home.alt) * 1000),
            round(clamp(vel[0] * 100, -32767, 32767)),
            round(clamp(vel[1] * 100, -32767, 32767)),
            round(clamp(vel[2] * 100, -32767, 32767)), hdg)

    def send_local_position_ned(self) -> None:
        """LOCAL_POSITION_NED: metres and m/s, origin = this vehicle's home."""
        v = self.v
        x, y, z = v.estimated_position()
        vel = v.pm.vel
        self.frames.local_position_ned_send(v.time_boot_ms(), x, y, z, vel[0], vel[1], vel[2])

    def send_gps_raw_int(self) -> None:
        """GPS_RAW_INT: 3-D fix, 10 satellites, ground speed cm/s, course cdeg; during the
        boot the stage's fix type (no fix: position 0, no satellites, eph unknown)."""
        v = self.v
        fix = v.boot_state.current().gps_fix
        if fix < GPS_FIX_3D:
            self.frames.gps_raw_int_send(int((v.now - v.boot) * 1e6), fix, 0, 0, 0,
                                         UINT16_UNKNOWN, UINT16_UNKNOWN, 0, COURSE_UNKNOWN, 0)
            return
        lat, lon, alt = self._geodetic()
        vel = v.pm.vel
        gs = math.hypot(vel[0], vel[1])
        cog = (int(math.degrees(math.atan2(vel[1], vel[0])) % 360.0 * 100) % 36000
               if gs > MIN_COURSE_SPEED else COURSE_UNKNOWN)
        self.frames.gps_raw_int_send(int((v.now - v.boot) * 1e6), fix, round(lat * 1e7),
                                     round(lon * 1e7), round(alt * 1000), GPS_EPH, GPS_EPV,
                                     int(gs * 100), cog, GPS_SATELLITES)

    def send_gps_global_origin(self) -> None:
        """GPS_GLOBAL_ORIGIN: the local origin (= home)."""
        h = self.v.home
        self.frames.gps_global_origin_send(round(h.lat * 1e7), round(h.lon * 1e7),
                                           round(h.alt * 1000))

    def send_attitude(self) -> None:
        """ATTITUDE: roll, pitch, yaw (rad) and rates (rad/s)."""
        pm = self.v.pm
        roll, pitch = pm.attitude()
        self.frames.attitude_send(self.v.time_boot_ms(), roll, pitch, pm.yaw, 0.0, 0.0,
                                  pm.yaw_rate)

    def send_attitude_quaternion(self) -> None:
        """ATTITUDE_QUATERNION: the same attitude as a quaternion (w, x, y, z)."""
        pm = self.v.pm
        roll, pitch = pm.attitude()
        yaw = pm.yaw
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        self.frames.attitude_quaternion_send(
            self.v.time_boot_ms(), cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, 0.0, 0.0, pm.yaw_rate)

    def send_vfr_hud(self) -> None:
        """VFR_HUD: ground speed m/s, heading deg, throttle %, altitude AMSL m, climb m/s."""
        v = self.v
        vel = v.pm.vel
        gs = math.hypot(vel[0], vel[1])
        thr = 0 if not v.armed else int(clamp(50 - 5 * v.pm.acc[2], 0, 100))
        self.frames.vfr_hud_send(gs, gs, int(math.degrees(v.pm.yaw) % 360), thr,
                                 v.home.alt - v.estimated_position()[2], -vel[2])

    def send_position_target_local_ned(self) -> None:
        """POSITION_TARGET_LOCAL_NED: the active external target (NED)."""
        t = self.v.target
        p = t.pos or [0.0, 0.0, 0.0]
        self.frames.position_target_local_ned_send(
            self.v.time_boot_ms(), M.MAV_FRAME_LOCAL_NED, t.type_mask, p[0], p[1], p[2],
            t.vel[0], t.vel[1], t.vel[2], t.acc[0], t.acc[1], t.acc[2],
            t.yaw if t.yaw is not None else 0.0, t.yaw_rate if t.yaw_rate is not None else 0.0)

    def send_battery_status(self) -> None:
        """BATTERY_STATUS: total voltage in voltages[0] (mV), current cA, consumed mAh."""
        b = self.v.battery
        volts = [int(b.voltage * 1000)] + [CELL_UNUSED] * 9
        self.frames.battery_status_send(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO,
                                        BATTERY_TEMPERATURE, volts, int(b.current * 100),
                                        int(b.consumed_mah), -1, round(b.soc * 100))

    def send_autopilot_version(self) -> None:
        """AUTOPILOT_VERSION: capabilities of the flavour, version, uid."""
        f = self.v.flavour
        self.frames.autopilot_version_send(
            f.capabilities, f.sw_version, 0, 0, 0, b"\x00" * 8, b"\x00" * 8, b"\x00" * 8,
            USB_VENDOR, USB_PRODUCT, UID_BASE + self.v.sysid)

    def send_home_position(self) -> None:
        """HOME_POSITION: lat/lon degE7, alt AMSL mm; local x, y, z = 0 (home is the origin)."""
        v = self.v
        h = v.home
        self.frames.home_position_send(round(h.lat * 1e7), round(h.lon * 1e7),
                                       round(h.alt * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                       0.0, 0.0, 0.0, int((v.now - v.boot) * 1e6))

    def landed_state(self) -> int:
        """MAV_LANDED_STATE from the flight state."""
        v = self.v
        if v.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if v.flight_mode.is_landing():
            return M.MAV_LANDED_STATE_LANDING
        if v.flight_mode.is_taking_off() or v.target.kind == TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        return M.MAV_LANDED_STATE_IN_AIR

    def send_extended_sys_state(self) -> None:
        """EXTENDED_SYS_STATE: VTOL undefined, landed state."""
        self.frames.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state())

    def send_ekf_status_report(self) -> None:
        """EKF_STATUS_REPORT (ArduPilot): the boot stage's flags, healthy once the position
        estimate is good (DroneKit's ``is_armable`` / ``ekf_ok`` wait for them), small
        variances then."""
        stage = self.v.boot_state.current()
        var = EKF_VARIANCE if stage.position else 1.0
        self.frames.ekf_status_report_send(stage.ekf_flags, var, var, var, var, 0.0, 0.0)

    def send_rc_channels(self) -> None:
        """RC_CHANNELS: pulse widths (µs) of the overridden or resting channels."""
        ch = self.v.rc.channels()
        self.frames.rc_channels_send(self.v.time_boot_ms(), len(ch), *ch,
                                     *([UNUSED] * (18 - len(ch))), RSSI_UNKNOWN)
