"""The simulated vehicle: a composition of its parts, driven by the fleet's loop.

A :class:`Vehicle` is driven through three entry points: :meth:`Vehicle.on_datagram` (a
UDP packet arrived), :meth:`Vehicle.step` (one fixed physics step of ``dt`` s) and
:meth:`Vehicle.service` (send what is due). It never blocks and never raises out of
these: bad input is dropped and counted in :attr:`Vehicle.stats`.

Frames: the state is local NED (metres, m/s) relative to the vehicle's home, which is
also its LOCAL_POSITION_NED origin; GLOBAL_POSITION_INT goes through WGS-84 (pymap3d).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.physics import GRAVITY, Battery, GpsNoise, Limits, PointMass, Wind
from vehicle_sim.vehicle.boot import Boot
from vehicle_sim.vehicle.commands import CommandTable
from vehicle_sim.vehicle.control import IDLE, PositionControl
from vehicle_sim.vehicle.endpoint import Endpoint, VehicleStats
from vehicle_sim.vehicle.failsafe import Failsafes
from vehicle_sim.vehicle.fast_decode import is_input_frame
from vehicle_sim.vehicle.flavour import LOW_BATTERY_SOC, flavour_named
from vehicle_sim.vehicle.flight_modes import FlightMode, build_modes
from vehicle_sim.vehicle.land_detector import LandDetector
from vehicle_sim.vehicle.messages import MessageHandlers
from vehicle_sim.vehicle.missions import MESSAGE_IDS as MISSION_MESSAGE_IDS
from vehicle_sim.vehicle.missions import Missions
from vehicle_sim.vehicle.parameters import ParamProtocol
from vehicle_sim.vehicle.rc import RcInput
from vehicle_sim.vehicle.setpoints import SetpointDecoder
from vehicle_sim.vehicle.signing import VehicleSigning
from vehicle_sim.vehicle.state import Home, Target
from vehicle_sim.vehicle.streams import MAX_RATE, StreamScheduler
from vehicle_sim.vehicle.telemetry import Telemetry

M = mavlink
HOUSEKEEPING_INTERVAL = 0.5  # s between peer expiry / tlog flushes
CURRENT_HOVER = 15.0  # A in the air
CURRENT_PER_ACCEL = 2.0  # A per m/s^2 of horizontal acceleration
CURRENT_ARMED_IDLE = 2.0  # A armed on the ground
CURRENT_DISARMED = 0.3  # A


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
    clock : the vehicle's clock (s); every part reads :attr:`now` taken from it.
    signing_key : a 32-byte MAVLink 2 signing key: the vehicle boots with signing on.
    """

    def __init__(self, sysid: int, flavour: str, home: Home, dt: float = 0.01,
                 wind: Wind | None = None, gps_noise: GpsNoise | None = None,
                 max_peers: int = 8, peer_timeout: float = 10.0,
                 clock: Callable[[], float] = time.monotonic,
                 signing_key: bytes | None = None) -> None:
        self.flavour = flavour_named(flavour)
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be 1..255, got {sysid}")
        self.sysid = sysid
        self.home = home
        self.dt = dt
        self.clock = clock
        self.boot = clock()
        self.now = self.boot  # s, the clock's time at the last entry point
        self.sim_time = 0.0  # s of simulated time: advances dt per physics step
        self.params = self.flavour.new_params(sysid)
        self.rng = random.Random(sysid)
        self.wind = wind or Wind()
        self.gps = gps_noise or GpsNoise()
        self.pm = PointMass(Limits(), tau=self.params["SIM_ACC_TC"],
                            drag=self.params["SIM_DRAG"])
        self.battery = Battery()
        # flight state (NED m relative to home)
        self.armed = False
        self.armed_at = 0.0  # sim_time of arming
        self.landed = True
        self.hold_target: list[float] = [0.0, 0.0, 0.0]
        self.takeoff_alt = 0.0  # m above home
        self.takeoff_xy = (0.0, 0.0)
        self.target = Target()  # guided / offboard target
        self.yaw_target = 0.0
        self.cmd_acc = (0.0, 0.0, GRAVITY)
        self.sp_last = -1.0e9  # when the last valid setpoint arrived (PX4 offboard signal)
        self.reboot_due: float | None = None  # clock time of an accepted reboot (s)
        self.reboots = 0
        # parts
        self.control = PositionControl(self)
        self.boot_state = Boot(self)
        self.land_detector = LandDetector(self)
        self.failsafes = Failsafes(self)
        self.modes: dict[int, FlightMode] = build_modes(self)
        self.flight_mode = self.modes[self.flavour.initial_mode]
        self.setpoints = SetpointDecoder(self)
        self.commands = CommandTable(self)
        self.param_protocol = ParamProtocol(self)
        self.missions = Missions(self)
        self.messages = MessageHandlers(self)
        self.rc = RcInput(self)
        # the message table: every incoming message id the vehicle handles
        self._handlers: dict[int, Callable[[Any], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.messages.on_heartbeat,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self.commands.on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self.commands.on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: self.messages.on_set_mode,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self.setpoints.on_local,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self.setpoints.on_global,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self.param_protocol.on_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self.param_protocol.on_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self.param_protocol.on_set,
            **dict.fromkeys(MISSION_MESSAGE_IDS, self.missions.on_message),
            M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self.messages.on_request_data_stream,
            M.MAVLINK_MSG_ID_TIMESYNC: self.messages.on_timesync,
            M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: self.rc.on_override,
            M.MAVLINK_MSG_ID_MANUAL_CONTROL: self.rc.on_manual_control,
        }
        self.endpoint = Endpoint(sysid, self._handlers, max_peers, peer_timeout)
        self.endpoint.field_handlers = {
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self.setpoints.on_local_fields,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT: self.setpoints.on_global_fields,
        }
        self.stats: VehicleStats = self.endpoint.stats
        self.signing = VehicleSigning(self, signing_key)
        self._handlers[M.MAVLINK_MSG_ID_SETUP_SIGNING] = self.signing.on_setup_signing
        self.endpoint.use_signing(self.signing)
        self.telemetry = Telemetry(self)
        self._apply_limits()
        self.streams = StreamScheduler(self.telemetry.senders,
                                       lambda: self.flavour.default_intervals(self.params),
                                       self.now)
        self._last_housekeeping = self.now
        self.quiet_until = -math.inf
        """Clock time (s) before which :meth:`service` has nothing to do (a fleet need not
        call it then)."""
        # the fleet's SteadyFlight while it holds this vehicle's flight state (its objects
        # are then written from its arrays when read: see vehicle_sim.batch), and the row
        self.batch: Any = None
        self.batch_row = 0

    # ------------------------------------------------------------------ state
    @property
    def px4(self) -> bool:
        """True for the PX4 flavour."""
        return self.flavour.name == "px4"

    @property
    def mode(self) -> int:
        """custom_mode of the current flight mode."""
        return self.flight_mode.custom_mode

    @property
    def mode_name(self) -> str:
        """Name of the current flight mode (``GUIDED``, ``OFFBOARD``, ``AUTO_LOITER``, ...)."""
        return self.flight_mode.name

    @property
    def gcs_failsafe(self) -> bool:
        """The GCS heartbeat-loss failsafe is in force."""
        return self.failsafes.gcs_failsafe

    @property
    def peers(self) -> dict[tuple[str, int], Any]:
        """The UDP peers being answered, by address."""
        return self.endpoint.peers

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

    def estimated_position(self) -> tuple[float, float, float]:
        """Position the autopilot believes (true + GPS error), NED m relative to home."""
        p, o = self.pm.pos, self.gps.offset
        return (p[0] + o[0], p[1] + o[1], p[2] + o[2])

    _est_pos = estimated_position

    def time_boot_ms(self) -> int:
        """Milliseconds since the vehicle booted (uint32 wrap)."""
        return int((self.now - self.boot) * 1000.0) & 0xFFFFFFFF

    # ------------------------------------------------------------------ transport
    def attach(self, transport: Any, outs: list[tuple[str, int]], tlog: Any = None) -> None:
        """Give the vehicle its bound UDP transport, --out endpoints and optional tlog."""
        self.endpoint.attach(transport, outs, tlog)

    def detach(self) -> None:
        """Drop the transport and tlog (the fleet closes them)."""
        self.endpoint.attach(None, self.endpoint.outs, None)

    def on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        """Handle one UDP datagram from ``addr``; never raises."""
        input_frame = is_input_frame(data)
        if self.batch is not None:
            self.batch.before_datagram(self, input_frame)
        self.now = self.clock()
        if not input_frame:
            self.quiet_until = -math.inf  # a message may leave work for the next service
        signing = self.signing
        if signing.enabled:
            signing.tick()  # (a reply is signed at the wall clock's time at least)
        self.endpoint.receive(data, addr, self.now)

    def service(self) -> None:
        """Send every stream message that is due, queued PARAM_VALUEs, housekeeping.

        Until the earliest of these is due (:meth:`_next_work`) and while no message came
        in and no entry point changed the state, a call only reads the clock."""
        now = self.now = self.clock()
        if now < self.quiet_until:
            return
        if self.reboot_due is not None and now >= self.reboot_due:
            self.reboot()
        signing = self.signing
        if signing.enabled:
            signing.tick()
        if self.param_protocol.queue:
            self.param_protocol.drain()
        self.missions.update(now)
        if now - self._last_housekeeping >= HOUSEKEEPING_INTERVAL:
            self._last_housekeeping = now
            self.endpoint.expire_peers(now)
        self.streams.service(now)
        self.quiet_until = self._next_work()

    def _next_work(self) -> float:
        """Clock time (s) of the next thing :meth:`service` does: a stream message, the
        housekeeping, a scheduled reboot; ``-inf`` (every call) while PARAM_VALUEs are
        queued or a mission transfer is under way. (The signing clock is kept before
        anything is sent: here and when a datagram comes in.)"""
        if self.param_protocol.queue or self.missions.busy:
            return -math.inf
        due = min(self.streams.next_send, self._last_housekeeping + HOUSEKEEPING_INTERVAL)
        return due if self.reboot_due is None else min(due, self.reboot_due)

    # ------------------------------------------------------------------ parameters
    def _apply_limits(self) -> None:
        p = self.params
        lim = self.pm.limits
        lim.tilt = self.flavour.tilt_limit(p)
        lim.speed = max(p["SIM_SPEED_MAX"], 0.1)
        self.pm.tau = max(p["SIM_ACC_TC"], 0.0)
        self.pm.drag = max(p["SIM_DRAG"], 0.0)
        self.control.input_tc = max(p["SIM_AIN_TC"], 0.0)
        self.control.input_jerk = max(p["SIM_AIN_JERK"], 0.0)
        self.control.gains = self.flavour.gains(p)
        self.control.param_speeds = self.flavour.speeds(p)
        # (action parameter, 0 = off; timeout s) of the GCS failsafe, read every step
        self.gcs_failsafe_setting = self.flavour.gcs_failsafe(p)
        # a new capacity keeps the charge state: the pack is swapped for a full-size one
        self.battery.capacity = max(p[self.flavour.battery_capacity_param], 1.0)

    def set_param(self, name: str, value: float) -> float:
        """Set a parameter as PARAM_SET would (limits and stream rates follow); returns
        the stored value. Raises ``KeyError`` for names this flavour does not have and
        ``ValueError`` for non-finite values."""
        stored = self.params.set(name, value)
        self.quiet_until = -math.inf
        if name.startswith("SR0_") or name == "MAV_0_MODE":
            self.streams.reset(self.now)
        self._apply_limits()
        return stored

    def set_stream_rate(self, name: str, rate: float) -> None:
        """Make ``rate`` (Hz, 0 off) the default rate of message ``name`` (e.g.
        ``ATTITUDE``), as ``mavlink stream -s NAME -r HZ`` in a PX4 startup script does;
        SET_MESSAGE_INTERVAL still overrides it. Raises ``ValueError`` for a message this
        vehicle cannot stream or a rate outside 0..MAX_RATE."""
        msg_id = getattr(M, f"MAVLINK_MSG_ID_{name}", None)
        if not (math.isfinite(rate) and 0.0 <= rate <= MAX_RATE):
            raise ValueError(f"stream {name}: rate must be 0..{MAX_RATE:g} Hz, got {rate!r}")
        self.quiet_until = -math.inf
        if msg_id is None or not self.streams.set_boot_rate(msg_id, rate, self.now):
            raise ValueError(f"stream {name}: not a message the {self.flavour.name} vehicle "
                             "streams")

    # ------------------------------------------------------------------ arming and modes
    def arm_refusal(self) -> str | None:
        """Why arming is refused now (the flavour's STATUSTEXT), or None."""
        mode = self.flight_mode
        if not mode.allows_arming():
            return self.flavour.not_armable_text(mode.spec)
        reason = mode.arming_refusal()
        return reason if reason is not None else self.prearm_failure()

    def prearm_failure(self) -> str | None:
        """The failing pre-arm check (the flavour's STATUSTEXT), or None."""
        booting = self.boot_state.reason(not self.flight_mode.manual)
        if booting is not None:
            return booting
        if self.battery.soc <= LOW_BATTERY_SOC:
            return self.flavour.low_battery_text
        return None

    def position_estimate_ok(self) -> bool:
        """The estimator has its global position (a stage of :mod:`vehicle_sim.vehicle.boot`)."""
        return self.boot_state.current().position

    def arm(self) -> None:
        """Arm the motors (no checks)."""
        self.armed = True
        self.armed_at = self.sim_time
        self.control.reset_integral()
        self.land_detector.armed()
        self.missions.service.write_home()
        self.telemetry.statustext(self.flavour.armed_text, M.MAV_SEVERITY_INFO)
        self.flight_mode.on_arm()

    def disarm(self, why: str) -> None:
        """Disarm the motors; ``why`` goes into the STATUSTEXT."""
        if not self.armed:
            return
        self.armed = False
        self.target = Target()
        self.telemetry.statustext(f"Disarmed: {why}"[:50], M.MAV_SEVERITY_INFO)

    def set_mode(self, custom_mode: int) -> tuple[bool, str]:
        """Switch flight mode with the flavour's rules; returns (accepted, reason)."""
        mode = self.modes.get(custom_mode)
        if mode is None:
            return False, "Unknown mode"
        checked = self.armed or not self.flavour.free_mode_change_disarmed
        if checked and mode.needs_offboard_signal and not self.offboard_signal_ok():
            return False, "Switching to Offboard is currently not available"
        if mode is self.flight_mode:
            return True, ""
        refusal = mode.entry_refusal() if checked else None
        if refusal is not None:
            return False, refusal
        self.flight_mode.exit()
        self.flight_mode = mode
        self.control.reset_mode_settings()
        mode.enter()
        if self.flavour.heartbeat_on_mode_change:
            self.streams.push(M.MAVLINK_MSG_ID_HEARTBEAT)
            self.quiet_until = -math.inf
        return True, ""

    def set_fixed_yaw(self, yaw: float, rate: float) -> None:
        """Turn to ``yaw`` (rad, NED heading) at up to ``rate`` rad/s; replaces the
        target's yaw (MAV_CMD_CONDITION_YAW)."""
        self.yaw_target = yaw
        self.control.yaw_slew = rate
        self.target.yaw = None
        self.target.yaw_rate = None

    def start_takeoff(self, alt: float) -> None:
        """Begin a climb to ``alt`` m above home from here."""
        self.takeoff_alt = alt
        self.takeoff_xy = (self.pm.pos[0], self.pm.pos[1])
        self.land_detector.lift_off()
        if self.flavour.takeoff_is_guided_target:
            self.target = Target("takeoff", stamp=self.sim_time)

    def offboard_signal_ok(self) -> bool:
        """PX4: the offboard signal is present while the last setpoint is no older than
        COM_OF_LOSS_T (commander's offboardCheck); one setpoint is enough to switch, as
        MAVSDK's ``offboard.start()`` after a single ``set_*`` relies on."""
        return self.now - self.sp_last <= self.params["COM_OF_LOSS_T"]

    # ------------------------------------------------------------------ reboot
    def schedule_reboot(self, delay: float) -> None:
        """Restart the autopilot ``delay`` s from now (after an accepted reboot command's
        ACK has gone out)."""
        self.reboot_due = self.now + delay
        self.quiet_until = -math.inf

    def reboot(self) -> None:
        """Restart the autopilot now, as a power cycle or watchdog reset would.

        The boot clock (``time_boot_ms``) and the simulated time start again from zero; the
        vehicle is disarmed on the ground below where it was (one in flight falls: no
        thrust), in the flavour's boot mode, with the default streams (SET_MESSAGE_INTERVAL
        is not stored); parameters, home, missions, the signing key and the battery are
        kept. The firmware refuses the reboot command while armed; a test that wants a
        reboot in flight calls this directly.
        """
        if self.batch is not None:
            self.batch.release(self)
        self.now = self.boot = self.clock()
        self.sim_time = 0.0
        self.reboot_due = None
        self.reboots += 1
        self.armed = False
        self.landed = True
        pm = self.pm
        pm.pos[2] = 0.0
        pm.vel[:] = [0.0, 0.0, 0.0]
        pm.acc[:] = [0.0, 0.0, 0.0]
        pm.yaw_rate = 0.0
        pm.on_ground = True
        self.hold_target = [pm.pos[0], pm.pos[1], 0.0]
        self.takeoff_alt = 0.0
        self.target = Target()
        self.cmd_acc = (0.0, 0.0, GRAVITY)
        self.sp_last = -1.0e9
        self.control = PositionControl(self)
        self.land_detector = LandDetector(self)
        self.failsafes = Failsafes(self)
        self.modes = build_modes(self)
        self.flight_mode = self.modes[self.flavour.initial_mode]
        self.streams.overrides.clear()
        self.streams.reset(self.now)
        self._last_housekeeping = self.now
        self.quiet_until = -math.inf

    # ------------------------------------------------------------------ physics tick
    def step(self) -> None:
        """One fixed physics step of ``dt`` seconds: failsafes, controller, integration.

        Flight logic (land detector, auto-disarm, GUID_TIMEOUT) runs on :attr:`sim_time`,
        so a fleet that skips steps under load never mixes it with the wall clock; link
        timeouts (GCS heartbeat, offboard signal) run on the clock the messages came in by.
        """
        if self.batch is not None:
            self.batch.release(self)
        dt = self.dt
        now = self.now = self.clock()
        self.sim_time += dt
        self.failsafes.check(now)
        if not self.boot_state.done:
            self.boot_state.update()
        cmd = self.flight_mode.run(dt) if self.armed else IDLE
        self.cmd_acc = cmd
        wind = self.wind
        if wind.gust > 0.0:
            wind.step(dt)
        gps = self.gps
        if gps.sigma > 0.0:
            gps.step(dt)
        pm = self.pm
        armed = self.armed
        pm.step(dt, cmd, armed, wind.velocity)
        if armed or pm.yaw_rate:
            self.control.yaw()
        self.land_detector.update(dt)  # may disarm (touchdown, auto-disarm)
        if self.armed:
            if self.landed:
                amps = CURRENT_ARMED_IDLE
            else:
                acc = pm.acc
                amps = CURRENT_HOVER + CURRENT_PER_ACCEL * math.hypot(acc[0], acc[1])
        else:
            amps = CURRENT_DISARMED
        self.battery.step(dt, amps)

    # ------------------------------------------------------------------ snapshot
    def snapshot(self) -> dict[str, Any]:
        """A plain-dict view of the state (NED m, m/s; for tests and logs)."""
        return {
            "sysid": self.sysid, "flavour": self.flavour.name, "mode": self.mode,
            "mode_name": self.mode_name, "armed": self.armed, "landed": self.landed,
            "pos": self.position_ned, "vel": self.velocity_ned, "yaw": self.pm.yaw,
            "battery": self.battery.soc, "peers": len(self.peers),
            "target": self.target.kind,
        }
