"""One simulated multirotor: MAVLink endpoint, flight modes, controllers, physics.

A :class:`Vehicle` is driven by its fleet's event loop through three entry points:
:meth:`Vehicle.on_datagram` (a UDP packet arrived), :meth:`Vehicle.step` (one fixed
physics step of ``dt`` seconds) and :meth:`Vehicle.service` (send what is due). It never
blocks and never raises out of these: bad input is dropped and counted in
:attr:`Vehicle.stats`.

Frames: the state is local NED (metres, m/s) relative to the vehicle's home, which is
also its LOCAL_POSITION_NED origin; GLOBAL_POSITION_INT goes through WGS-84 (pymap3d).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import modes as fm
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS, ParamTable
from vehicle_sim.physics import (
    GRAVITY,
    Battery,
    GpsNoise,
    Limits,
    PointMass,
    Wind,
    clamp,
    limit_norm2,
    pos_vel_control,
)

ARDUPILOT = "ardupilot"
PX4 = "px4"
FLAVOURS = (ARDUPILOT, PX4)

FORCE_ARM = 2989.0  # ArduPilot's magic force-arm value (param2)
FORCE_DISARM = 21196.0  # force disarm (both) / force arm (PX4)

# SET_POSITION_TARGET type_mask bits
_POS_IGNORE = 0x7
_VEL_IGNORE = 0x38
_ACC_IGNORE = 0x1C0
_FORCE = 0x200
_YAW_IGNORE = 0x400
_YAW_RATE_IGNORE = 0x800

# ArduPilot REQUEST_DATA_STREAM groups -> (SR0_ parameter, message ids)
AP_STREAM_GROUPS: dict[int, tuple[str, tuple[int, ...]]] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("SR0_RAW_SENS", ()),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SR0_EXT_STAT", (1, 24, 85, 245)),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: ("SR0_RC_CHAN", ()),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: ("SR0_RAW_CTRL", ()),
    mavlink.MAV_DATA_STREAM_POSITION: ("SR0_POSITION", (33, 32)),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("SR0_EXTRA1", (30,)),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("SR0_EXTRA2", (74,)),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("SR0_EXTRA3", (147, 2)),
}

# PX4's default stream set of a normal-mode UDP link (Hz)
PX4_DEFAULT_RATES: dict[int, float] = {
    0: 1.0,  # HEARTBEAT
    1: 1.0,  # SYS_STATUS
    2: 1.0,  # SYSTEM_TIME
    24: 1.0,  # GPS_RAW_INT
    30: 15.0,  # ATTITUDE
    32: 1.0,  # LOCAL_POSITION_NED
    33: 5.0,  # GLOBAL_POSITION_INT
    49: 1.0,  # GPS_GLOBAL_ORIGIN
    74: 4.0,  # VFR_HUD
    85: 1.5,  # POSITION_TARGET_LOCAL_NED
    147: 0.5,  # BATTERY_STATUS
    242: 0.5,  # HOME_POSITION
    245: 1.0,  # EXTENDED_SYS_STATE
}

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)

_CAPS_COMMON = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
CAPABILITIES = {
    ARDUPILOT: _CAPS_COMMON | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
    PX4: _CAPS_COMMON | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
}
# flight_sw_version: major.minor.patch, FIRMWARE_VERSION_TYPE_OFFICIAL
SW_VERSION = {ARDUPILOT: (4 << 24) | (5 << 16) | (7 << 8) | 255,
              PX4: (1 << 24) | (15 << 16) | (0 << 8) | 255}

_GLOBAL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)

MAX_SANE_POS = 1.0e6  # m
MAX_SANE_VEL = 1.0e3  # m/s
MAX_SANE_ACC = 1.0e3  # m/s^2


@dataclass
class Home:
    """A vehicle's home and local origin: WGS-84 ``lat``/``lon`` (deg), ``alt`` AMSL (m)."""

    lat: float
    lon: float
    alt: float


@dataclass
class VehicleStats:
    """Counters of one vehicle's receive path and output (all counts since start)."""

    rx_datagrams: int = 0
    rx_messages: int = 0
    rx_bad_crc: int = 0
    rx_bad_data: int = 0
    rx_truncated: int = 0
    rx_unknown_msgid: int = 0
    rx_not_for_us: int = 0
    rx_peer_rejected: int = 0
    rx_handler_errors: int = 0
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    setpoints_ignored: int = 0
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def rx_dropped(self) -> int:
        """Every message or byte run the receive path dropped."""
        return (self.rx_bad_crc + self.rx_bad_data + self.rx_truncated + self.rx_unknown_msgid
                + self.rx_not_for_us + self.rx_peer_rejected + self.rx_handler_errors)


@dataclass
class _Peer:
    parser: mavlink.MAVLink
    last_seen: float


@dataclass
class _Target:
    """An external target (NED, relative to home). kind: pos, vel, accel, posvel, none."""

    kind: str = "none"
    pos: list[float] | None = None
    vel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    acc: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float | None = None
    yaw_rate: float | None = None
    stamp: float = 0.0
    type_mask: int = 0
    frame: int = 1


class _Sink:
    """File-like object given to pymavlink: every packed packet goes to the vehicle."""

    __slots__ = ("_emit",)

    def __init__(self, emit: Callable[[bytes], None]) -> None:
        self._emit = emit

    def write(self, buf: bytes) -> None:
        self._emit(buf)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


class Vehicle:
    """A simulated ArduPilot Copter or PX4 multirotor.

    Parameters
    ----------
    sysid : MAVLink system id (component id is always 1, the autopilot).
    flavour : ``"ardupilot"`` or ``"px4"``.
    home : home / local origin (WGS-84, AMSL metres).
    dt : physics step, s.
    wind, gps_noise : disturbances (seeded by the fleet).
    max_peers : how many UDP peers are answered at once.
    peer_timeout : seconds of silence after which a peer is forgotten.
    """

    def __init__(self, sysid: int, flavour: str, home: Home, dt: float = 0.01,
                 wind: Wind | None = None, gps_noise: GpsNoise | None = None,
                 max_peers: int = 8, peer_timeout: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if flavour not in FLAVOURS:
            raise ValueError(f"flavour must be one of {FLAVOURS}, got {flavour!r}")
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be 1..255, got {sysid}")
        self.sysid = sysid
        self.flavour = flavour
        self.px4 = flavour == PX4
        self.home = home
        self.dt = dt
        self.clock = clock
        self.boot = clock()
        self.now = self.boot
        self.stats = VehicleStats()
        self.params = ParamTable(PX4_PARAMS if self.px4 else ARDUPILOT_PARAMS, bytewise=self.px4)
        self.params.set("MAV_SYS_ID" if self.px4 else "SYSID_THISMAV", sysid)
        self.modes = fm.PX4_MODES if self.px4 else fm.ARDUPILOT_MODES
        self.mav = mavlink.MAVLink(_Sink(self._emit), srcSystem=sysid, srcComponent=1)
        self.max_peers = max_peers
        self.peer_timeout = peer_timeout
        self.peers: dict[tuple[str, int], _Peer] = {}
        self.outs: list[tuple[str, int]] = []
        self.transport: Any = None
        self.tlog: Any = None
        self.rng = random.Random(sysid)
        self.wind = wind or Wind()
        self.gps = gps_noise or GpsNoise()
        self.pm = PointMass(Limits(), tau=self.params["SIM_ACC_TC"],
                            drag=self.params["SIM_DRAG"])
        self.battery = Battery()
        # flight state
        self.armed = False
        self.armed_at = 0.0
        self.landed = True
        self.was_airborne = False
        self.ground_time = 1.0
        self.mode = fm.PX4_HOLD if self.px4 else fm.AP_STABILIZE
        self.behaviour = self.modes[self.mode].behaviour
        self.hold_target: list[float] = [0.0, 0.0, 0.0]
        self.takeoff_alt = 0.0  # m above home
        self.takeoff_xy = (0.0, 0.0)
        self.rtl_phase = "climb"
        self.target = _Target()  # guided / offboard target
        self.yaw_target = 0.0
        self.cmd_acc = (0.0, 0.0, GRAVITY)
        # PX4 offboard signal
        self.sp_last = -1.0e9
        # GCS failsafe
        self.gcs_last_hb = -1.0
        self.gcs_failsafe = False
        self.offboard_failsafe = False
        self._statustext_last: dict[str, float] = {}
        # streams: effective interval (s, 0 = off) and next due time per message id
        self.intervals: dict[int, float] = {}
        self.overrides: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self._old_intervals: dict[int, float] = {}
        self._next_any = 0.0
        self._param_queue: list[int] = []
        self._last_housekeeping = self.now
        self._apply_limits()
        self._reset_streams()
        self._senders: dict[int, Callable[[], None]] = {
            0: self.send_heartbeat, 1: self.send_sys_status, 2: self.send_system_time,
            24: self.send_gps_raw_int, 30: self.send_attitude, 31: self.send_attitude_quaternion,
            32: self.send_local_position_ned, 33: self.send_global_position_int,
            49: self.send_gps_global_origin, 74: self.send_vfr_hud,
            85: self.send_position_target_local_ned, 147: self.send_battery_status,
            148: self.send_autopilot_version, 242: self.send_home_position,
            245: self.send_extended_sys_state,
        }
        self._handlers: dict[int, Callable[[Any], None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_sp_local,
            mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self._on_sp_global,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            mavlink.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_count,
            mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
            mavlink.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
        }

    # ------------------------------------------------------------------ properties
    @property
    def mode_name(self) -> str:
        """Name of the current flight mode (``GUIDED``, ``OFFBOARD``, ``AUTO_LOITER``, ...)."""
        return self.modes[self.mode].name

    @property
    def position_ned(self) -> tuple[float, float, float]:
        """True position, NED m relative to home."""
        p = self.pm.pos
        return (p[0], p[1], p[2])

    @property
    def velocity_ned(self) -> tuple[float, float, float]:
        """True velocity, NED m/s."""
        v = self.pm.vel
        return (v[0], v[1], v[2])

    @property
    def altitude(self) -> float:
        """Height above home, m (up positive)."""
        return -self.pm.pos[2]

    def _est_pos(self) -> tuple[float, float, float]:
        p, o = self.pm.pos, self.gps.offset
        return (p[0] + o[0], p[1] + o[1], p[2] + o[2])

    def time_boot_ms(self) -> int:
        """Milliseconds since the vehicle booted (uint32 wrap)."""
        return int((self.now - self.boot) * 1000.0) & 0xFFFFFFFF

    # ------------------------------------------------------------------ transport
    def attach(self, transport: Any, outs: list[tuple[str, int]], tlog: Any = None) -> None:
        """Give the vehicle its bound UDP transport, --out endpoints and optional tlog."""
        self.transport = transport
        self.outs = list(outs)
        self.tlog = tlog

    def _emit(self, buf: bytes) -> None:
        self.stats.tx_messages += 1
        self.stats.tx_bytes += len(buf)
        tr = self.transport
        if tr is not None:
            for addr in self.peers:
                try:
                    tr.sendto(buf, addr)
                except OSError:
                    self.stats.tx_errors += 1
            for addr in self.outs:
                try:
                    tr.sendto(buf, addr)
                except OSError:
                    self.stats.tx_errors += 1
        if self.tlog is not None:
            self.tlog.write(buf)

    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """Handle one UDP datagram from ``addr``; never raises."""
        self.stats.rx_datagrams += 1
        now = self.now = self.clock()
        addr = (addr[0], addr[1])
        peer = self.peers.get(addr)
        if peer is None:
            if addr in self.outs:
                peer = _Peer(self._new_parser(), now)
            elif len(self.peers) >= self.max_peers:
                self.stats.rx_peer_rejected += 1
                return
            else:
                peer = _Peer(self._new_parser(), now)
                self.peers[addr] = peer
        peer.last_seen = now
        parser = peer.parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            self.stats.rx_bad_data += 1
            msgs = []
        if parser.buf_len() > 0:
            # a datagram is a whole number of frames; a leftover is a truncated frame
            self.stats.rx_truncated += 1
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        for msg in msgs:
            self._dispatch(msg)

    def _new_parser(self) -> mavlink.MAVLink:
        p = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        p.robust_parsing = True
        return p

    def _dispatch(self, msg: Any) -> None:
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_BAD_DATA:
            if "CRC" in str(getattr(msg, "reason", "")):
                self.stats.rx_bad_crc += 1
            else:
                self.stats.rx_bad_data += 1
            return
        if mid == mavlink.MAVLINK_MSG_ID_UNKNOWN:
            self.stats.rx_unknown_msgid += 1
            return
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, self.sysid):
            self.stats.rx_not_for_us += 1
            return
        tc = getattr(msg, "target_component", None)
        if tc is not None and ts is not None and tc not in (0, 1):
            self.stats.rx_not_for_us += 1
            return
        self.stats.rx_messages += 1
        name = msg.get_type()
        self.stats.by_type[name] = self.stats.by_type.get(name, 0) + 1
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))
        handler = self._handlers.get(mid)
        if handler is None:
            return
        try:
            handler(msg)
        except Exception:
            self.stats.rx_handler_errors += 1

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING,
                   key: str | None = None, min_interval: float = 0.0) -> None:
        """Send STATUSTEXT (<= 50 chars); ``key``/``min_interval`` rate-limit repeats (s)."""
        if key is not None:
            last = self._statustext_last.get(key, -1e9)
            if self.now - last < min_interval:
                return
            self._statustext_last[key] = self.now
        self.mav.statustext_send(severity, text.encode()[:50])

    # ------------------------------------------------------------------ streams
    def _apply_limits(self) -> None:
        p = self.params
        lim = self.pm.limits
        if self.px4:
            lim.tilt = math.radians(clamp(p["MPC_TILTMAX_AIR"], 1.0, 89.0))
        else:
            lim.tilt = math.radians(clamp(p["ANGLE_MAX"] / 100.0, 1.0, 89.0))
        lim.speed = max(p["SIM_SPEED_MAX"], 0.1)
        self.pm.tau = max(p["SIM_ACC_TC"], 0.0)
        self.pm.drag = max(p["SIM_DRAG"], 0.0)
        # a new capacity keeps the charge state: the pack is swapped for a full-size one
        self.battery.capacity = max(p["BAT1_CAPACITY" if self.px4 else "BATT_CAPACITY"], 1.0)

    def _reset_streams(self) -> None:
        self.intervals = {}
        if self.px4:
            for mid, hz in PX4_DEFAULT_RATES.items():
                self.intervals[mid] = 1.0 / hz
        else:
            self.intervals[0] = 1.0
            for sr, mids in AP_STREAM_GROUPS.values():
                hz = self.params[sr]
                for mid in mids:
                    self.intervals[mid] = 1.0 / hz if hz > 0 else 0.0
        for mid, iv in self.overrides.items():
            self.intervals[mid] = iv
        old = self.next_due
        old_iv = self._old_intervals
        # keep the phase of streams whose rate did not change
        self.next_due = {mid: (old[mid] if mid in old and old_iv.get(mid) == iv else self.now)
                         for mid, iv in self.intervals.items() if iv > 0}
        self._old_intervals = dict(self.intervals)
        self._next_any = self.now

    def set_message_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``interval_us`` -1 off, 0 default, else µs."""
        if msg_id not in self._senders or msg_id == 148:
            return False
        if interval_us == 0:
            self.overrides.pop(msg_id, None)
        elif interval_us < 0:
            self.overrides[msg_id] = 0.0
        else:
            self.overrides[msg_id] = max(interval_us * 1e-6, 0.001)
        self._reset_streams()
        return True

    def service(self) -> None:
        """Send every stream message that is due, queued PARAM_VALUEs, housekeeping."""
        now = self.now = self.clock()
        if self._param_queue:
            self._drain_params(20)
        if now - self._last_housekeeping >= 0.5:
            self._last_housekeeping = now
            self._housekeeping()
        if now < self._next_any:
            return
        nxt = now + 1.0
        for mid, due in self.next_due.items():
            if due <= now:
                iv = self.intervals[mid]
                self._senders[mid]()
                due += iv
                if due < now:
                    due = now + iv
                self.next_due[mid] = due
            if due < nxt:
                nxt = due
        self._next_any = nxt

    def _housekeeping(self) -> None:
        now = self.now
        for addr in [a for a, p in self.peers.items() if now - p.last_seen > self.peer_timeout]:
            del self.peers[addr]
        if self.tlog is not None:
            self.tlog.flush()

    # ------------------------------------------------------------------ messages out
    def _base_mode(self) -> int:
        bm = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.behaviour in ("hold", "guided", "offboard", "takeoff", "land", "rtl"):
            bm |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            if self.px4 and (self.mode >> 16) & 0xFF in (4, 6):
                bm |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if not self.px4 or self.behaviour == "manual":
            bm |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            bm |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    def _system_status(self) -> int:
        if self.gcs_failsafe or self.offboard_failsafe:
            return mavlink.MAV_STATE_CRITICAL
        if self.px4:
            return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAV_STATE_STANDBY if self.landed else mavlink.MAV_STATE_ACTIVE

    def send_heartbeat(self) -> None:
        """HEARTBEAT: quadrotor, flavour autopilot, true mode and armed flags."""
        ap = mavlink.MAV_AUTOPILOT_PX4 if self.px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, ap, self._base_mode(), self.mode,
                                self._system_status())

    def send_sys_status(self) -> None:
        """SYS_STATUS: sensors healthy, battery voltage (mV), current (cA), remaining (%)."""
        b = self.battery
        self.mav.sys_status_send(_SENSORS, _SENSORS, _SENSORS, 150,
                                 int(b.voltage * 1000), int(b.current * 100),
                                 round(b.soc * 100), 0, 0, 0, 0, 0, 0)

    def send_system_time(self) -> None:
        """SYSTEM_TIME: Unix time (µs) and boot time (ms)."""
        self.mav.system_time_send(int(time.time() * 1e6), self.time_boot_ms())

    def _geodetic(self) -> tuple[float, float, float]:
        n, e, d = self._est_pos()
        h = self.home
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, h.lat, h.lon, h.alt)
        return float(lat), float(lon), float(alt)

    def send_global_position_int(self) -> None:
        """GLOBAL_POSITION_INT: lat/lon degE7, alt AMSL mm, relative_alt mm, v cm/s NED."""
        lat, lon, alt = self._geodetic()
        v = self.pm.vel
        hdg = int(math.degrees(self.pm.yaw) % 360.0 * 100) % 36000
        self.mav.global_position_int_send(
            self.time_boot_ms(), round(lat * 1e7), round(lon * 1e7),
            round(alt * 1000), round((alt - self.home.alt) * 1000),
            round(clamp(v[0] * 100, -32767, 32767)),
            round(clamp(v[1] * 100, -32767, 32767)),
            round(clamp(v[2] * 100, -32767, 32767)), hdg)

    def send_local_position_ned(self) -> None:
        """LOCAL_POSITION_NED: metres and m/s, origin = this vehicle's home."""
        x, y, z = self._est_pos()
        v = self.pm.vel
        self.mav.local_position_ned_send(self.time_boot_ms(), x, y, z, v[0], v[1], v[2])

    def send_gps_raw_int(self) -> None:
        """GPS_RAW_INT: 3-D fix, 10 satellites, ground speed cm/s, course cdeg."""
        lat, lon, alt = self._geodetic()
        v = self.pm.vel
        gs = math.hypot(v[0], v[1])
        cog = int(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) % 36000 if gs > 0.2 else 65535
        self.mav.gps_raw_int_send(int((self.now - self.boot) * 1e6), 3, round(lat * 1e7),
                                  round(lon * 1e7), round(alt * 1000), 80, 120,
                                  int(gs * 100), cog, 10)

    def send_gps_global_origin(self) -> None:
        """GPS_GLOBAL_ORIGIN: the local origin (= home)."""
        h = self.home
        self.mav.gps_global_origin_send(round(h.lat * 1e7), round(h.lon * 1e7),
                                        round(h.alt * 1000))

    def send_attitude(self) -> None:
        """ATTITUDE: roll, pitch, yaw (rad) and rates (rad/s)."""
        roll, pitch = self.pm.attitude()
        self.mav.attitude_send(self.time_boot_ms(), roll, pitch, self.pm.yaw, 0.0, 0.0,
                               self.pm.yaw_rate)

    def send_attitude_quaternion(self) -> None:
        """ATTITUDE_QUATERNION: the same attitude as a quaternion (w, x, y, z)."""
        roll, pitch = self.pm.attitude()
        yaw = self.pm.yaw
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        self.mav.attitude_quaternion_send(
            self.time_boot_ms(), cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, 0.0, 0.0, self.pm.yaw_rate)

    def send_vfr_hud(self) -> None:
        """VFR_HUD: ground speed m/s, heading deg, throttle %, altitude AMSL m, climb m/s."""
        v = self.pm.vel
        gs = math.hypot(v[0], v[1])
        thr = 0 if not self.armed else int(clamp(50 - 5 * self.pm.acc[2], 0, 100))
        self.mav.vfr_hud_send(gs, gs, int(math.degrees(self.pm.yaw) % 360), thr,
                              self.home.alt - self._est_pos()[2], -v[2])

    def send_position_target_local_ned(self) -> None:
        """POSITION_TARGET_LOCAL_NED: the active external target (NED)."""
        t = self.target
        p = t.pos or [0.0, 0.0, 0.0]
        self.mav.position_target_local_ned_send(
            self.time_boot_ms(), mavlink.MAV_FRAME_LOCAL_NED, t.type_mask, p[0], p[1], p[2],
            t.vel[0], t.vel[1], t.vel[2], t.acc[0], t.acc[1], t.acc[2],
            t.yaw if t.yaw is not None else 0.0, t.yaw_rate if t.yaw_rate is not None else 0.0)

    def send_battery_status(self) -> None:
        """BATTERY_STATUS: total voltage in voltages[0] (mV), current cA, consumed mAh."""
        b = self.battery
        volts = [int(b.voltage * 1000)] + [65535] * 9
        self.mav.battery_status_send(0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                                     mavlink.MAV_BATTERY_TYPE_LIPO, 2500, volts,
                                     int(b.current * 100), int(b.consumed_mah), -1,
                                     round(b.soc * 100))

    def send_autopilot_version(self) -> None:
        """AUTOPILOT_VERSION: capabilities of the flavour, version, uid."""
        self.mav.autopilot_version_send(
            CAPABILITIES[self.flavour], SW_VERSION[self.flavour], 0, 0, 0,
            b"\x00" * 8, b"\x00" * 8, b"\x00" * 8, 0x1209, 0x5741, 0x5357000000000000 + self.sysid)

    def send_home_position(self) -> None:
        """HOME_POSITION: lat/lon degE7, alt AMSL mm; local x, y, z = 0 (home is the origin)."""
        h = self.home
        self.mav.home_position_send(round(h.lat * 1e7), round(h.lon * 1e7),
                                    round(h.alt * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                    0.0, 0.0, 0.0, int((self.now - self.boot) * 1e6))

    def landed_state(self) -> int:
        """MAV_LANDED_STATE from the flight state."""
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour == "land" or (self.behaviour == "rtl" and self.rtl_phase == "descend"):
            return mavlink.MAV_LANDED_STATE_LANDING
        if self.behaviour == "takeoff" or (self.target.kind == "takeoff"):
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def send_extended_sys_state(self) -> None:
        """EXTENDED_SYS_STATE: VTOL undefined, landed state."""
        self.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state())

    def _ack(self, msg: Any, command: int, result: int) -> None:
        self.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                  msg.get_srcComponent())

    # ------------------------------------------------------------------ messages in
    def _on_heartbeat(self, msg: Any) -> None:
        if msg.type != mavlink.MAV_TYPE_GCS:
            return
        if not self.px4 and msg.get_srcSystem() != int(self.params["SYSID_MYGCS"]):
            return
        self.gcs_last_hb = self.now
        if self.gcs_failsafe:
            self.gcs_failsafe = False
            self.statustext("GCS Failsafe Cleared", mavlink.MAV_SEVERITY_CRITICAL)

    def _on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            self.mav.timesync_send(int((self.now - self.boot) * 1e9), msg.ts1)

    def _on_request_data_stream(self, msg: Any) -> None:
        if self.px4:
            return
        rate = msg.req_message_rate if msg.start_stop else 0
        ids = list(AP_STREAM_GROUPS) if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL \
            else [msg.req_stream_id]
        for sid in ids:
            if sid in AP_STREAM_GROUPS:
                self.params.set(AP_STREAM_GROUPS[sid][0], min(rate, 50))
        self._reset_streams()

    def _on_mission_request_list(self, msg: Any) -> None:
        self.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                    getattr(msg, "mission_type", 0))

    def _on_mission_clear_all(self, msg: Any) -> None:
        self.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                  mavlink.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0))

    def _on_mission_count(self, msg: Any) -> None:
        result = mavlink.MAV_MISSION_ACCEPTED if msg.count == 0 else mavlink.MAV_MISSION_UNSUPPORTED
        if msg.count:
            self.statustext("Mission upload not supported by the simulator")
        self.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                  getattr(msg, "mission_type", 0))

    # parameters
    def _send_param(self, i: int) -> None:
        spec = self.params.spec(i)
        value, ptype = self.params.encode(spec.name)
        self.mav.param_value_send(spec.name.encode(), value, ptype, len(self.params), i)

    def _drain_params(self, n: int) -> None:
        batch, self._param_queue = self._param_queue[:n], self._param_queue[n:]
        for i in batch:
            self._send_param(i)

    def _on_param_request_list(self, msg: Any) -> None:
        self._param_queue = list(range(len(self.params)))

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", errors="replace")
        return str(raw).split("\x00", 1)[0]

    def _on_param_request_read(self, msg: Any) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.params):
                self._send_param(msg.param_index)
            return
        name = self._param_name(msg.param_id)
        if name in self.params:
            self._send_param(self.params.index(name))

    def set_param(self, name: str, value: float) -> float:
        """Set a parameter as PARAM_SET would (limits and stream rates follow); returns
        the stored value. Raises ``KeyError`` for names this flavour does not have and
        ``ValueError`` for non-finite values."""
        stored = self.params.set(name, value)
        if name.startswith("SR0_"):
            self._reset_streams()
        self._apply_limits()
        return stored

    def _on_param_set(self, msg: Any) -> None:
        name = self._param_name(msg.param_id)
        if name not in self.params:
            self.statustext(f"Unknown parameter {name}"[:50], key="param", min_interval=0.5)
            return
        value = self.params.decode(name, msg.param_value, msg.param_type)
        if not math.isfinite(value):
            self.statustext(f"{name}: invalid value", key="param", min_interval=0.5)
            return
        # like the real ones, a new MAV_SYS_ID/SYSID_THISMAV acts after a reboot only
        self.set_param(name, value)
        self._send_param(self.params.index(name))

    # commands
    def _on_command_long(self, msg: Any) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        result = self._command(msg, msg.command, p, None)
        if result is not None:
            self._ack(msg, msg.command, result)

    def _on_command_int(self, msg: Any) -> None:
        frame = msg.frame
        if frame in _GLOBAL_FRAMES:
            x, y = msg.x / 1e7, msg.y / 1e7
        else:
            x, y = float(msg.x), float(msg.y)
        p = [msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z]
        result = self._command(msg, msg.command, p, frame)
        if result is not None:
            self._ack(msg, msg.command, result)

    def _command(self, msg: Any, cmd: int, p: list[float], frame: int | None) -> int | None:
        C = mavlink
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._cmd_arm(p)
        if cmd == C.MAV_CMD_DO_SET_MODE:
            return self._cmd_set_mode(p[0], p[1], p[2])
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            return self._cmd_takeoff(p, frame)
        if cmd == C.MAV_CMD_NAV_LAND:
            return self._switch_result(fm.PX4_LAND if self.px4 else fm.AP_LAND)
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._switch_result(fm.PX4_RTL if self.px4 else fm.AP_RTL)
        if cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = _finite(p[0], p[1]) and self.set_message_interval(int(p[0]), p[1])
            return C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_FAILED
        if cmd == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if _finite(p[0]) else -1
            if mid not in self._senders:
                return C.MAV_RESULT_FAILED
            iv = self.intervals.get(mid, 0.0)
            self._ack(msg, cmd, C.MAV_RESULT_ACCEPTED)
            self.mav.message_interval_send(mid, round(iv * 1e6) if iv > 0 else -1)
            return None
        if cmd == C.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if _finite(p[0]) else -1
            sender = self._senders.get(mid)
            if sender is None:
                return C.MAV_RESULT_FAILED
            self._ack(msg, cmd, C.MAV_RESULT_ACCEPTED)
            sender()
            return None
        if cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, cmd, C.MAV_RESULT_ACCEPTED)
            self.send_autopilot_version()
            return None
        if cmd == C.MAV_CMD_DO_REPOSITION:
            return self._cmd_reposition(p, frame)
        return C.MAV_RESULT_UNSUPPORTED

    def _cmd_arm(self, p: list[float]) -> int:
        C = mavlink
        if p[0] == 1.0:
            if self.armed:
                return C.MAV_RESULT_ACCEPTED
            force = p[1] == (FORCE_DISARM if self.px4 else FORCE_ARM)
            reason = None if force else self._arm_refusal()
            if reason is not None:
                self.statustext(reason, C.MAV_SEVERITY_CRITICAL)
                return C.MAV_RESULT_TEMPORARILY_REJECTED if self.px4 else C.MAV_RESULT_FAILED
            self.arm()
            return C.MAV_RESULT_ACCEPTED
        if p[0] == 0.0:
            if not self.armed:
                return C.MAV_RESULT_ACCEPTED
            if p[1] != FORCE_DISARM and not self.landed:
                self.statustext("Disarming denied: not landed" if self.px4
                                else "Disarm: vehicle is flying", C.MAV_SEVERITY_CRITICAL)
                return C.MAV_RESULT_TEMPORARILY_REJECTED if self.px4 else C.MAV_RESULT_FAILED
            self.disarm("command")
            return C.MAV_RESULT_ACCEPTED
        return C.MAV_RESULT_UNSUPPORTED

    def _arm_refusal(self) -> str | None:
        mode = self.modes[self.mode]
        if not mode.armable:
            return (f"Arming denied: not in {mode.name}"[:50] if self.px4
                    else "Arm: Mode not armable")
        if self.px4 and self.mode == fm.PX4_OFFBOARD and not self._offboard_signal_ok():
            return "Arming denied: no offboard signal"
        if self.battery.soc <= 0.05:
            return "Arming denied: battery low" if self.px4 else "PreArm: Battery below minimum"
        return None

    def arm(self) -> None:
        """Arm the motors (no checks)."""
        self.armed = True
        self.armed_at = self.now
        self.was_airborne = False
        self.ground_time = 0.0
        self.statustext("Armed by external command" if self.px4 else "Arming motors",
                        mavlink.MAV_SEVERITY_INFO)
        if self.behaviour in ("hold", "guided", "manual"):
            self.hold_target = list(self.pm.pos)
        if self.px4 and self.mode == fm.PX4_TAKEOFF:
            self._start_takeoff(self.takeoff_alt)

    def disarm(self, why: str) -> None:
        """Disarm the motors; ``why`` goes into the STATUSTEXT."""
        if not self.armed:
            return
        self.armed = False
        self.target = _Target()
        self.statustext(f"Disarmed: {why}"[:50], mavlink.MAV_SEVERITY_INFO)

    def _switch_result(self, custom_mode: int) -> int:
        ok, text = self.set_mode(custom_mode)
        if ok:
            return mavlink.MAV_RESULT_ACCEPTED
        if text:
            self.statustext(text, mavlink.MAV_SEVERITY_CRITICAL)
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED if self.px4 else mavlink.MAV_RESULT_FAILED

    def _cmd_set_mode(self, base_mode: float, custom: float, sub: float) -> int:
        if not _finite(base_mode, custom):
            return mavlink.MAV_RESULT_DENIED
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if self.px4:
            cm = fm.px4_from_set_mode(base_mode, custom, sub)
            if cm is None:
                self.statustext("Unsupported mode", mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_UNSUPPORTED
        else:
            cm = int(custom)
            if cm not in self.modes:
                return mavlink.MAV_RESULT_FAILED
        return self._switch_result(cm)

    def _on_set_mode(self, msg: Any) -> None:
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        if self.px4:
            cm = msg.custom_mode if msg.custom_mode in self.modes else None
            result = self._switch_result(cm) if cm is not None else mavlink.MAV_RESULT_UNSUPPORTED
            self._ack(msg, mavlink.MAV_CMD_DO_SET_MODE, result)
        else:
            cm = msg.custom_mode
            result = self._switch_result(cm) if cm in self.modes else mavlink.MAV_RESULT_FAILED
            self._ack(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _cmd_takeoff(self, p: list[float], frame: int | None) -> int:
        C = mavlink
        if self.px4:
            alt = self.params["MIS_TAKEOFF_ALT"]
            if math.isfinite(p[6]) and p[6] - self.home.alt > 0.5:
                alt = p[6] - self.home.alt  # PX4: param7 is AMSL
            # PX4 switches to AUTO_TAKEOFF; a disarmed vehicle climbs once armed
            self.takeoff_alt = alt
            self.set_mode(fm.PX4_TAKEOFF)
            return C.MAV_RESULT_ACCEPTED
        if frame is not None and frame not in (C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                               C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return C.MAV_RESULT_DENIED
        alt = p[6]
        reason = None
        if not math.isfinite(alt):
            reason = "Takeoff: bad altitude"
        elif not self.armed:
            reason = "Takeoff: not armed"
        elif self.mode != fm.AP_GUIDED:
            reason = f"Takeoff: not supported in {self.mode_name}"
        elif not self.landed:
            reason = "Takeoff: already flying"
        elif alt <= self.altitude:
            reason = "Takeoff: altitude below current"
        if reason is not None:
            self.statustext(reason, C.MAV_SEVERITY_WARNING)
            return C.MAV_RESULT_FAILED
        self._start_takeoff(alt)
        return C.MAV_RESULT_ACCEPTED

    def _cmd_reposition(self, p: list[float], frame: int | None) -> int:
        C = mavlink
        if not self.armed or self.landed:
            self.statustext("Reposition: vehicle not flying")
            return C.MAV_RESULT_DENIED if not self.px4 else C.MAV_RESULT_TEMPORARILY_REJECTED
        lat, lon, alt = p[4], p[5], p[6]
        if not _finite(lat, lon) or abs(lat) > 90 or abs(lon) > 180:
            return C.MAV_RESULT_DENIED
        if not math.isfinite(alt):
            alt_amsl = self.home.alt - self.pm.pos[2]
        elif frame in (C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT) or (frame is None and self.px4):
            alt_amsl = alt
        else:
            alt_amsl = self.home.alt + alt
        n, e, d = pymap3d.geodetic2ned(lat, lon, alt_amsl, self.home.lat, self.home.lon,
                                       self.home.alt)
        if self.px4:
            self.set_mode(fm.PX4_HOLD)
            self.hold_target = [float(n), float(e), min(float(d), -0.5)]
        else:
            if self.mode != fm.AP_GUIDED:
                if not int(p[1]) & 1:  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
                    return C.MAV_RESULT_DENIED
                self.set_mode(fm.AP_GUIDED)
            self.target = _Target("pos", [float(n), float(e), min(float(d), -0.5)],
                                  stamp=self.now, type_mask=0xDF8)
        return C.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ modes
    def set_mode(self, custom_mode: int) -> tuple[bool, str]:
        """Switch flight mode with the flavour's rules; returns (accepted, reason)."""
        mode = self.modes.get(custom_mode)
        if mode is None:
            return False, "Unknown mode"
        if mode.behaviour == "refuse":
            return False, f"Flight mode change failed: {mode.name}"[:50]
        if custom_mode == fm.PX4_OFFBOARD and self.px4 and not self._offboard_signal_ok():
            return False, "Switching to Offboard is currently not available"
        if custom_mode == self.mode:
            return True, ""
        prev = self.mode
        self.mode = custom_mode
        self.behaviour = mode.behaviour
        self.offboard_failsafe = False if custom_mode == fm.PX4_OFFBOARD else self.offboard_failsafe
        self._enter_behaviour(prev)
        return True, ""

    def _stopping_point(self) -> list[float]:
        p, v = self.pm.pos, self.pm.vel
        a = 2.5
        return [p[0] + v[0] * abs(v[0]) / (2 * a), p[1] + v[1] * abs(v[1]) / (2 * a),
                p[2] + v[2] * abs(v[2]) / (2 * a)]

    def _enter_behaviour(self, prev: int) -> None:
        b = self.behaviour
        if b in ("hold", "manual"):
            self.hold_target = self._stopping_point()
        elif b == "guided":
            self.target = _Target()
            self.hold_target = self._stopping_point()
        elif b == "land":
            self.hold_target = list(self.pm.pos)
        elif b == "rtl":
            self.rtl_phase = "climb"
            self.hold_target = list(self.pm.pos)
        elif b == "takeoff":
            if self.armed:
                self._start_takeoff(self.takeoff_alt or self.params["MIS_TAKEOFF_ALT"])
            else:
                self.takeoff_alt = self.takeoff_alt or self.params["MIS_TAKEOFF_ALT"]

    def _start_takeoff(self, alt: float) -> None:
        self.takeoff_alt = alt
        self.takeoff_xy = (self.pm.pos[0], self.pm.pos[1])
        self.landed = False
        self.ground_time = 0.0
        if not self.px4:
            self.target = _Target("takeoff", stamp=self.now)

    def _offboard_signal_ok(self) -> bool:
        """PX4: the offboard signal is present while the last setpoint is no older than
        COM_OF_LOSS_T (commander's offboardCheck); one setpoint is enough to switch, as
        MAVSDK's ``offboard.start()`` after a single ``set_*`` relies on."""
        return self.now - self.sp_last <= self.params["COM_OF_LOSS_T"]

    # ------------------------------------------------------------------ setpoints
    def _refuse_setpoint(self, text: str) -> None:
        self.stats.setpoints_rejected += 1
        self.statustext(text, mavlink.MAV_SEVERITY_WARNING, key="sp", min_interval=1.0)
        if not self.px4 and self.mode == fm.AP_GUIDED and not self.landed:
            # ArduPilot: "input is not valid so stop" (guided init: hold here)
            self.target = _Target("pos", self._stopping_point(), stamp=self.now, type_mask=0xDF8)

    def _on_sp_local(self, msg: Any) -> None:
        frame = msg.coordinate_frame
        C = mavlink
        if self.px4:
            ok_frames = (C.MAV_FRAME_LOCAL_NED, C.MAV_FRAME_BODY_NED)
        else:
            ok_frames = (C.MAV_FRAME_LOCAL_NED, C.MAV_FRAME_LOCAL_OFFSET_NED,
                         C.MAV_FRAME_BODY_NED, C.MAV_FRAME_BODY_OFFSET_NED)
        if not self.px4 and self.mode != fm.AP_GUIDED:
            self.stats.setpoints_ignored += 1
            return
        if frame not in ok_frames:
            self.stats.setpoints_ignored += 1
            if not self.px4 and not self.landed:
                self.target = _Target("pos", self._stopping_point(), stamp=self.now,
                                      type_mask=0xDF8)
            return
        body = frame in (C.MAV_FRAME_BODY_NED, C.MAV_FRAME_BODY_OFFSET_NED)
        offset = frame in (C.MAV_FRAME_LOCAL_OFFSET_NED, C.MAV_FRAME_BODY_NED,
                           C.MAV_FRAME_BODY_OFFSET_NED)
        self._take_setpoint(msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                            (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate, body, offset,
                            frame)

    def _on_sp_global(self, msg: Any) -> None:
        C = mavlink
        if not self.px4 and self.mode != fm.AP_GUIDED:
            self.stats.setpoints_ignored += 1
            return
        tm = msg.type_mask
        pos = (0.0, 0.0, 0.0)
        if not tm & _POS_IGNORE:
            lat, lon = msg.lat_int / 1e7, msg.lon_int / 1e7
            if abs(lat) > 90 or abs(lon) > 180 or not math.isfinite(msg.alt):
                self._refuse_setpoint("Setpoint refused: bad location")
                return
            if msg.coordinate_frame in (C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT):
                alt = msg.alt
            elif msg.coordinate_frame in (C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                          C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                          C.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                          C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
                alt = self.home.alt + msg.alt
            else:
                self.stats.setpoints_ignored += 1
                return
            n, e, d = pymap3d.geodetic2ned(lat, lon, alt, self.home.lat, self.home.lon,
                                           self.home.alt)
            pos = (float(n), float(e), float(d))
        self._take_setpoint(tm, pos, (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz),
                            msg.yaw, msg.yaw_rate, False, False, C.MAV_FRAME_LOCAL_NED)

    def _take_setpoint(self, tm: int, pos: tuple[float, float, float],
                       vel: tuple[float, float, float], acc: tuple[float, float, float],
                       yaw: float, yaw_rate: float, body: bool, offset: bool, frame: int) -> None:
        use_pos = not tm & _POS_IGNORE
        use_vel = not tm & _VEL_IGNORE
        use_acc = not tm & _ACC_IGNORE
        if tm & _FORCE and use_acc:
            self.stats.setpoints_ignored += 1
            if not self.px4:
                self._refuse_setpoint("Setpoint refused: force not supported")
            return
        if use_pos and use_acc and not use_vel and not self.px4:
            self._refuse_setpoint("Setpoint refused: unsupported type_mask")
            return
        if not (use_pos or use_vel or use_acc) and tm & _YAW_IGNORE and tm & _YAW_RATE_IGNORE:
            self.stats.setpoints_ignored += 1
            return
        for used, vals, lim in ((use_pos, pos, MAX_SANE_POS), (use_vel, vel, MAX_SANE_VEL),
                                (use_acc, acc, MAX_SANE_ACC)):
            if used and not all(math.isfinite(v) and abs(v) <= lim for v in vals):
                self._refuse_setpoint("Setpoint refused: non-finite or huge value")
                return
        use_yaw = not tm & _YAW_IGNORE
        use_yaw_rate = not tm & _YAW_RATE_IGNORE
        if (use_yaw and not math.isfinite(yaw)) or (use_yaw_rate and not math.isfinite(yaw_rate)):
            self._refuse_setpoint("Setpoint refused: non-finite yaw")
            return
        yawc = self.pm.yaw
        c, s = math.cos(yawc), math.sin(yawc)

        def rot(v: tuple[float, float, float]) -> list[float]:
            if not body:
                return [v[0], v[1], v[2]]
            return [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]

        p = rot(pos) if use_pos else None
        if p is not None and offset:
            cur = self._est_pos()
            p = [p[0] + cur[0], p[1] + cur[1], p[2] + cur[2]]
        kind = ("posvel" if use_pos and use_vel else "vel" if use_vel else
                "accel" if use_acc and not use_pos else "pos" if use_pos else "yaw")
        # PX4: every valid setpoint is offboard signal, whatever the mode
        if self.px4:
            self.sp_last = self.now
            if self.mode != fm.PX4_OFFBOARD:
                self._store_target(kind, p, vel, acc, use_vel, use_acc, tm, frame, yaw,
                                   yaw_rate, use_yaw, use_yaw_rate, rot)
                self.stats.setpoints_accepted += 1
                return
        elif self.landed or not self.armed:
            # ArduPilot: setpoints do nothing on the ground
            self.stats.setpoints_ignored += 1
            return
        self._store_target(kind, p, vel, acc, use_vel, use_acc, tm, frame, yaw, yaw_rate,
                           use_yaw, use_yaw_rate, rot)
        self.stats.setpoints_accepted += 1

    def _store_target(self, kind: str, p: list[float] | None, vel: tuple[float, float, float],
                      acc: tuple[float, float, float], use_vel: bool, use_acc: bool, tm: int,
                      frame: int, yaw: float, yaw_rate: float, use_yaw: bool,
                      use_yaw_rate: bool, rot: Callable[[tuple[float, float, float]], list[float]],
                      ) -> None:
        t = self.target
        prev_kind = t.kind
        nt = _Target(kind, p, rot(vel) if use_vel else [0.0, 0.0, 0.0],
                     rot(acc) if use_acc else [0.0, 0.0, 0.0], stamp=self.now, type_mask=tm,
                     frame=frame)
        if use_yaw:
            nt.yaw = _wrap_pi(yaw + (self.pm.yaw if frame in (8, 9) else 0.0))
        if use_yaw_rate:
            nt.yaw_rate = yaw_rate
        if kind == "accel" and not self.px4:
            # Copter integrates acceleration into its position and velocity targets
            if prev_kind == "accel" and t.pos is not None:
                nt.pos = t.pos
                nt.vel = t.vel
            else:
                nt.pos = list(self.pm.pos)
                nt.vel = list(self.pm.vel)
        if kind == "yaw":
            nt.kind = prev_kind if prev_kind not in ("none", "takeoff") else "pos"
            nt.pos = t.pos if t.pos is not None else list(self.pm.pos)
            nt.vel, nt.acc = t.vel, t.acc
        self.target = nt

    # ------------------------------------------------------------------ physics tick
    def step(self) -> None:
        """One fixed physics step of ``dt`` seconds: failsafes, controller, integration."""
        dt = self.dt
        self.now = self.clock()
        self._failsafes()
        cmd = self._controller(dt)
        self.cmd_acc = cmd
        self.wind.step(dt)
        self.gps.step(dt)
        wind = self.wind.velocity
        self.pm.step(dt, cmd, self.armed, wind)
        self._yaw_control(dt)
        self._land_detector(dt)
        if self.armed:
            flying = not self.landed
            amps = 15.0 + 2.0 * math.hypot(self.pm.acc[0], self.pm.acc[1]) if flying else 2.0
        else:
            amps = 0.3
        self.battery.step(dt, amps)

    def _yaw_control(self, dt: float) -> None:
        t = self.target
        if not self.armed or self.landed:
            self.pm.yaw_rate = 0.0
            return
        if self.behaviour in ("guided", "offboard") and t.yaw_rate is not None and t.yaw is None:
            self.pm.yaw_rate = clamp(t.yaw_rate, -3.0, 3.0)
            return
        if self.behaviour in ("guided", "offboard") and t.yaw is not None:
            self.yaw_target = t.yaw
        self.pm.yaw_rate = clamp(2.0 * _wrap_pi(self.yaw_target - self.pm.yaw), -1.5, 1.5)

    def _land_detector(self, dt: float) -> None:
        if self.pm.on_ground:
            self.ground_time += dt
            descending = self.cmd_acc[2] >= -0.3 or not self.armed
            if not self.landed and self.ground_time > 0.5 and descending:
                self.landed = True
                self._on_landed()
        else:
            self.ground_time = 0.0
            if self.landed and self.pm.pos[2] < -0.2:
                self.landed = False
            if not self.landed:
                self.was_airborne = True
        if self.armed and self.landed:
            if self.px4:
                limit = self.params["COM_DISARM_LAND" if self.was_airborne else "COM_DISARM_PRFLT"]
                since = max(self.armed_at, self.now - self.ground_time)
                if limit > 0 and self.now - since > limit:
                    self.disarm("auto disarm on land" if self.was_airborne else "auto preflight")
            else:
                limit = self.params["DISARM_DELAY"]
                since = max(self.armed_at, self.now - self.ground_time)
                if limit > 0 and self.now - since > limit and self.target.kind != "takeoff":
                    self.disarm("auto disarm")

    def _on_landed(self) -> None:
        self.target = _Target()
        if not self.armed:
            return
        if not self.px4 and (self.behaviour == "land" or self.behaviour == "rtl"):
            self.disarm("landed")
        self.was_airborne = self.was_airborne or self.behaviour in ("land", "rtl")

    def _speeds(self) -> tuple[float, float, float]:
        p = self.params
        if self.px4:
            return p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]
        return p["WPNAV_SPEED"] / 100.0, p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0

    def _hold(self, target: list[float], v_xy: float | None = None) -> tuple[float, float, float]:
        vxy, vup, vdn = self._speeds()
        est = list(self._est_pos())
        return pos_vel_control(est, self.pm.vel, (target[0], target[1], target[2]),
                               (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), v_xy or vxy, vup, vdn)

    def _controller(self, dt: float) -> tuple[float, float, float]:
        if not self.armed:
            return (0.0, 0.0, GRAVITY)
        b = self.behaviour
        t = self.target
        if b == "takeoff" or (b == "guided" and t.kind == "takeoff"):
            return self._takeoff_control()
        if self.landed:
            if b == "offboard":
                return self._offboard_on_ground()
            return (0.0, 0.0, GRAVITY)  # idle on the ground
        if b == "guided":
            return self._guided_control(dt)
        if b == "offboard":
            return self._offboard_control()
        if b == "land":
            return self._land_control(self.hold_target)
        if b == "rtl":
            return self._rtl_control()
        return self._hold(self.hold_target)

    def _takeoff_control(self) -> tuple[float, float, float]:
        vxy, vup, vdn = self._speeds()
        if self.px4:
            vup = min(vup, self.params["MPC_TKO_SPEED"])
        tgt = [self.takeoff_xy[0], self.takeoff_xy[1], -self.takeoff_alt]
        if self.altitude >= self.takeoff_alt - 0.1:
            self.hold_target = tgt
            if self.px4:
                self.set_mode(fm.PX4_HOLD)
                self.hold_target = tgt
            else:
                self.target = _Target("pos", list(tgt), stamp=self.now, type_mask=0xDF8)
            return self._hold(tgt)
        return pos_vel_control(list(self._est_pos()), self.pm.vel, (tgt[0], tgt[1], tgt[2]),
                               (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), vxy, vup, vdn)

    def _land_control(self, xy: list[float]) -> tuple[float, float, float]:
        vxy, vup, vdn = self._speeds()
        if self.px4:
            vland = self.params["MPC_LAND_SPEED"]
        else:
            vland = self.params["LAND_SPEED"] / 100.0 if self.altitude < 10.0 else vdn
        est = self._est_pos()
        return pos_vel_control(list(est), self.pm.vel, (xy[0], xy[1], est[2]),
                               (0.0, 0.0, vland), (0.0, 0.0, 0.0), vxy, vup, max(vdn, vland))

    def _rtl_control(self) -> tuple[float, float, float]:
        p = self.params
        if self.px4:
            rtl_alt, speed = p["RTL_RETURN_ALT"], p["MPC_XY_CRUISE"]
        else:
            rtl_alt, speed = p["RTL_ALT"] / 100.0, p["WPNAV_SPEED"] / 100.0
        est = self._est_pos()
        if self.rtl_phase == "climb":
            alt = max(rtl_alt, -self.hold_target[2])
            if self.altitude >= alt - 0.3:
                self.rtl_phase = "return"
                self.hold_target = [0.0, 0.0, -alt]
            return self._hold([self.hold_target[0], self.hold_target[1], -alt])
        if self.rtl_phase == "return":
            if math.hypot(est[0], est[1]) < 0.5 and math.hypot(*self.pm.vel[:2]) < 0.5:
                self.rtl_phase = "descend"
            return self._hold([0.0, 0.0, self.hold_target[2]], speed)
        return self._land_control([0.0, 0.0])

    def _guided_control(self, dt: float) -> tuple[float, float, float]:
        t = self.target
        vxy, vup, vdn = self._speeds()
        est = list(self._est_pos())
        timeout = self.params["GUID_TIMEOUT"]
        if t.kind in ("vel", "accel", "posvel") and self.now - t.stamp > timeout:
            # GUID_TIMEOUT: velocity and acceleration targets zeroed, stays in GUIDED
            self.target = t = _Target("vel", None, stamp=self.now, type_mask=0xDC7)
            self.statustext("Guided: setpoint timeout, stopping", key="guid_to", min_interval=1.0)
        if t.kind == "none":
            return self._hold(self.hold_target)
        if t.kind == "pos":
            return pos_vel_control(est, self.pm.vel, tuple(t.pos), (0.0, 0.0, 0.0),
                                   (0.0, 0.0, 0.0), vxy, vup, vdn)
        if t.kind == "posvel":
            return pos_vel_control(est, self.pm.vel, tuple(t.pos), tuple(t.vel), tuple(t.acc),
                                   vxy, vup, vdn)
        if t.kind == "vel":
            return pos_vel_control(est, self.pm.vel, None, tuple(t.vel), tuple(t.acc),
                                   vxy, vup, vdn)
        # accel: integrate into velocity and position targets
        opts = int(self.params["GUID_OPTIONS"])
        raw_xy = bool(opts & 32)
        no_pos_xy = bool(opts & 16)
        a = t.acc
        pv, pp = t.vel, t.pos
        pv[0] += a[0] * dt
        pv[1] += a[1] * dt
        pv[2] += a[2] * dt
        pv[0], pv[1] = limit_norm2(pv[0], pv[1], vxy)
        pv[2] = clamp(pv[2], -vup, vdn)
        pp[0] += pv[0] * dt
        pp[1] += pv[1] * dt
        pp[2] += pv[2] * dt
        cz = pos_vel_control(est, self.pm.vel, (est[0], est[1], pp[2]), (0.0, 0.0, pv[2]),
                             (0.0, 0.0, a[2]), vxy, vup, vdn)[2]
        if raw_xy:
            pp[0], pp[1] = est[0], est[1]
            pv[0], pv[1] = self.pm.vel[0], self.pm.vel[1]
            return (a[0], a[1], cz)
        if no_pos_xy:
            pp[0], pp[1] = est[0], est[1]
        c = pos_vel_control(est, self.pm.vel, (pp[0], pp[1], pp[2]), (pv[0], pv[1], 0.0),
                            (a[0], a[1], 0.0), vxy, vup, vdn)
        return (c[0], c[1], cz)

    def _offboard_cmd(self) -> tuple[float, float, float]:
        t = self.target
        vxy, vup, vdn = self._speeds()
        est = list(self._est_pos())
        if t.kind == "accel":
            return (t.acc[0], t.acc[1], t.acc[2])
        if t.kind in ("pos", "posvel", "yaw"):
            return pos_vel_control(est, self.pm.vel, tuple(t.pos or est), tuple(t.vel),
                                   tuple(t.acc), vxy, vup, vdn)
        if t.kind == "vel":
            return pos_vel_control(est, self.pm.vel, None, tuple(t.vel), tuple(t.acc),
                                   vxy, vup, vdn)
        return self._hold(self.hold_target)

    def _offboard_on_ground(self) -> tuple[float, float, float]:
        t = self.target
        up = ((t.kind == "accel" and t.acc[2] < -0.5)
              or (t.kind in ("vel", "posvel") and t.vel[2] < -0.3)
              or (t.kind in ("pos", "posvel") and t.pos is not None
                  and t.pos[2] < self.pm.pos[2] - 0.3))
        if not up:
            return (0.0, 0.0, GRAVITY)
        self.landed = False
        self.ground_time = 0.0
        return self._offboard_cmd()

    def _offboard_control(self) -> tuple[float, float, float]:
        return self._offboard_cmd()

    # ------------------------------------------------------------------ failsafes
    def _failsafes(self) -> None:
        now = self.now
        if (self.px4 and self.mode == fm.PX4_OFFBOARD
                and now - self.sp_last > self.params["COM_OF_LOSS_T"]):
            self.offboard_failsafe = True
            act = int(self.params["COM_OBL_RC_ACT"])
            self.statustext("Failsafe: offboard signal lost", mavlink.MAV_SEVERITY_CRITICAL)
            self._failsafe_action_px4({3: 2, 4: 3, 6: 6, 7: 6}.get(act, 1))
        if self.gcs_last_hb < 0 or self.gcs_failsafe or not self.armed:
            return
        if self.px4:
            act = int(self.params["NAV_DLL_ACT"])
            timeout = self.params["COM_DL_LOSS_T"]
        else:
            act = int(self.params["FS_GCS_ENABLE"])
            timeout = self.params["FS_GCS_TIMEOUT"]
        if act == 0 or now - self.gcs_last_hb <= timeout:
            return
        self.gcs_failsafe = True
        if self.px4:
            self.statustext("Failsafe: no GCS connection", mavlink.MAV_SEVERITY_CRITICAL)
            self._failsafe_action_px4(act)
            return
        self.statustext("GCS Failsafe", mavlink.MAV_SEVERITY_CRITICAL)
        if self.landed:
            self.disarm("GCS failsafe")
        elif act in (4, 5):
            self.set_mode(fm.AP_LAND)
        else:
            self.set_mode(fm.AP_RTL)

    def _failsafe_action_px4(self, act: int) -> None:
        """PX4 link-loss action: 1 Hold, 2 RTL, 3 Land, 5 Terminate, 6 Disarm."""
        if act == 2:
            self.set_mode(fm.PX4_RTL)
        elif act == 3:
            self.set_mode(fm.PX4_LAND)
        elif act in (5, 6):
            self.set_mode(fm.PX4_HOLD)
            self.armed = False
            self.statustext("Failsafe: motors off", mavlink.MAV_SEVERITY_EMERGENCY)
        else:
            self.set_mode(fm.PX4_HOLD)

    # ------------------------------------------------------------------ snapshot
    def snapshot(self) -> dict[str, Any]:
        """A plain-dict view of the state (NED m, m/s; for tests and logs)."""
        return {
            "sysid": self.sysid, "flavour": self.flavour, "mode": self.mode,
            "mode_name": self.mode_name, "armed": self.armed, "landed": self.landed,
            "pos": self.position_ned, "vel": self.velocity_ned, "yaw": self.pm.yaw,
            "battery": self.battery.soc, "peers": len(self.peers),
            "target": self.target.kind,
        }
