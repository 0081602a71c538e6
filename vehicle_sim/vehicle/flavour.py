"""The autopilot's policy: ArduPilot Copter and PX4 as facts and a few methods.

A :class:`Flavour` carries what differs between the two autopilots: parameter table,
mode table, result codes of refusals, the texts they send, which setpoints they take,
their stream defaults, failsafe action maps and the few commands whose semantics differ
(NAV_TAKEOFF, DO_REPOSITION). The vehicle's parts ask the flavour; none of them branches
on the autopilot's name.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import modes as fm
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS, ParamSpec, ParamTable
from vehicle_sim.physics import GRAVITY, clamp
from vehicle_sim.vehicle.boot import ARDUPILOT_BOOT, PX4_BOOT, BootStage
from vehicle_sim.vehicle.control import YAW_RATE_MAX, Gains
from vehicle_sim.vehicle.failsafe import (
    AP_GCS_ACTIONS,
    PX4_LINK_LOSS_ACTIONS,
    PX4_OFFBOARD_LOSS_ACTIONS,
    FailsafeAction,
)
from vehicle_sim.vehicle.rc import RcInput, mode_switch_position
from vehicle_sim.vehicle.setpoints import MASK_POSITION, Target
from vehicle_sim.vehicle.state import finite, wrap_pi
from vehicle_sim.vehicle.streams import (
    AP_HEARTBEAT_INTERVAL,
    AP_STREAM_GROUPS,
    PX4_DEFAULT_RATES,
    PX4_MODE_RATES,
)

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink

ARDUPILOT = "ardupilot"
PX4 = "px4"
FLAVOURS = (ARDUPILOT, PX4)

AP_FORCE_ARM = 2989.0  # ArduPilot's magic force-arm value (ARM_DISARM param2)
FORCE_DISARM = 21196.0  # force disarm (both) / force arm (PX4)
LOW_BATTERY_SOC = 0.05  # arming refused at or below this state of charge
MIN_REPOSITION_DEPTH = -0.5  # m NED: a reposition target is at least 0.5 m up

_RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_AMSL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
DO_REPOSITION_CHANGE_MODE = 1  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
# MAV_CMD_DO_CHANGE_SPEED param1
SPEED_AIR, SPEED_GROUND, SPEED_CLIMB, SPEED_DESCENT = 0, 1, 2, 3
# PX4 COM_RC_OVERRIDE bits
PX4_OVERRIDE_AUTO, PX4_OVERRIDE_OFFBOARD = 1, 2
PX4_AUTO_MAIN, PX4_OFFBOARD_MAIN = 4, 6

_CAPS_COMMON = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


def sw_version(major: int, minor: int, patch: int) -> int:
    """AUTOPILOT_VERSION.flight_sw_version of an official release."""
    return (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL


class Flavour:
    """What one autopilot does; subclasses fill in the facts."""

    name: str
    autopilot: int  # MAV_AUTOPILOT_*
    param_specs: tuple[ParamSpec, ...]
    bytewise_params: bool
    sysid_param: str
    battery_capacity_param: str
    modes: dict[int, fm.ModeSpec]
    initial_mode: int
    land_mode: int
    rtl_mode: int
    hold_mode: int
    position_mode: int  # the stick mode that holds position (a failsafe's fallback)
    capabilities: int
    sw_version: int
    force_arm: float
    refused: int  # MAV_RESULT of a refused command
    not_flying_result: int  # DO_REPOSITION while on the ground
    set_mode_ack_command: int | None  # COMMAND_ACK.command answering SET_MODE (None: no ack)
    unknown_set_mode_result: int  # SET_MODE with a custom_mode not in the table
    free_mode_change_disarmed: bool  # while disarmed every known mode is entered at once
    heartbeat_on_mode_change: bool  # a HEARTBEAT goes out at once after a mode change
    unknown_interval_result: int  # SET_MESSAGE_INTERVAL of a message it cannot stream
    fixed_interval_messages: frozenset[int]  # SET_MESSAGE_INTERVAL refused (FAILED) for these
    unknown_request_result: int  # MAV_CMD_REQUEST_MESSAGE of a message it cannot send
    named_param_index: int | None  # PARAM_VALUE.param_index answering by name (None: its own)
    param_type_must_match: bool  # PARAM_SET whose param_type is not the parameter's: ignored
    echoes_refused_param: bool  # a refused PARAM_SET (NaN) gets PARAM_VALUE of the kept value
    protocol_version: int | None  # PROTOCOL_VERSION.version sent on request (None: refused)
    armed_text: str
    disarm_flying_text: str
    low_battery_text: str
    gcs_failsafe_text: str
    # setpoints
    local_frames: frozenset[int]
    setpoint_mode: int | None  # setpoints act only in this mode (None: in any mode)
    setpoint_is_offboard_signal: bool  # every valid setpoint feeds the offboard signal
    setpoints_ignored_on_ground: bool
    invalid_setpoint_stops: bool  # a refused setpoint in flight holds at the stopping point
    refuses_force: bool  # a FORCE setpoint is refused with a STATUSTEXT (else ignored)
    supports_pos_accel: bool  # position + acceleration without velocity
    integrates_accel: bool  # acceleration targets integrated into vel / pos targets
    takeoff_is_guided_target: bool  # NAV_TAKEOFF climbs as a guided target
    disarms_on_landing: bool  # LAND / RTL disarm at touchdown
    reposition_long_alt_amsl: bool  # DO_REPOSITION by COMMAND_LONG: param7 is AMSL
    requests_data_streams: bool  # REQUEST_DATA_STREAM sets the stream rates
    # boot (vehicle.boot)
    boot_stages: tuple[BootStage, ...]  # the stages of the boot, in order
    boot_mav_state: int  # HEARTBEAT system_status (MAV_STATE) until the init ends
    zeroes_unknown_position: bool  # GLOBAL_POSITION_INT of 0s before the fix (else none)
    init_resets_mode: bool  # the end of the init replaces a mode set during it
    prearm_display_text: str  # prefix of the periodic failing-check text ("" = none)
    # signing (vehicle.signing)
    unsigned_accepted: frozenset[int]  # message ids accepted unsigned while signing is on
    setup_signing_while_armed: bool  # SETUP_SIGNING obeyed while armed

    def new_params(self, sysid: int) -> ParamTable:
        """A fresh parameter table with the system id set."""
        table = ParamTable(self.param_specs, bytewise=self.bytewise_params)
        table.set(self.sysid_param, sysid)
        return table

    def base_flags(self, spec: fm.ModeSpec, manual: bool) -> int:
        """HEARTBEAT base_mode of a mode, without the armed flag."""
        raise NotImplementedError

    def system_state(self, armed: bool, landed: bool) -> int:
        """HEARTBEAT system_status (MAV_STATE) outside a failsafe."""
        raise NotImplementedError

    def tilt_limit(self, params: ParamTable) -> float:
        """Maximum lean angle, rad."""
        raise NotImplementedError

    def boot_refusal_text(self, reason: str) -> str:
        """STATUSTEXT of an arming request refused while the boot check ``reason`` fails."""
        raise NotImplementedError

    def gains(self, params: ParamTable) -> Gains:
        """The position controller's gains."""
        return Gains()

    def default_intervals(self, params: ParamTable) -> dict[int, float]:
        """Stream intervals (s, 0 = off) by message id before any SET_MESSAGE_INTERVAL."""
        raise NotImplementedError

    def speeds(self, params: ParamTable) -> tuple[float, float, float]:
        """(horizontal, climb, descent) speed limits of the position controller, m/s."""
        raise NotImplementedError

    def takeoff_climb_speed(self, params: ParamTable, v_up: float) -> float:
        """Climb speed of a takeoff, m/s."""
        return v_up

    def land_speed(self, params: ParamTable, altitude: float, v_dn: float) -> float:
        """Descent speed of LAND at ``altitude`` m above home, m/s."""
        raise NotImplementedError

    def rtl_settings(self, params: ParamTable) -> tuple[float, float]:
        """(return altitude above home m, return speed m/s) of RTL."""
        raise NotImplementedError

    def accepts_gcs_heartbeat(self, msg: Any, params: ParamTable) -> bool:
        """Whether a GCS HEARTBEAT feeds the GCS failsafe."""
        return True

    def not_armable_text(self, spec: fm.ModeSpec) -> str:
        """STATUSTEXT of an arming refused in a mode that does not allow it."""
        raise NotImplementedError

    def mode_from_command(self, v: Vehicle, base_mode: float, custom: float,
                          sub: float) -> tuple[int | None, int]:
        """(custom_mode, result if None) for MAV_CMD_DO_SET_MODE params 1..3."""
        raise NotImplementedError

    def unknown_mode(self, v: Vehicle, custom_mode: int) -> None:
        """Say so when SET_MODE / DO_SET_MODE asks for a custom_mode not in the table."""

    def takeoff(self, v: Vehicle, p: list[float], frame: int | None) -> int:
        """MAV_CMD_NAV_TAKEOFF; returns the MAV_RESULT."""
        raise NotImplementedError

    def reposition(self, v: Vehicle, ned: tuple[float, float, float], flags: float) -> int:
        """MAV_CMD_DO_REPOSITION to ``ned`` (m from home) in flight; returns the MAV_RESULT."""
        raise NotImplementedError

    def auto_disarm(self, params: ParamTable, was_airborne: bool) -> tuple[float, str]:
        """(delay s, 0 = never; reason) of the disarm of an armed vehicle on the ground."""
        raise NotImplementedError

    def gcs_failsafe(self, params: ParamTable) -> tuple[int, float]:
        """(action parameter, 0 = off; timeout s) of the GCS heartbeat-loss failsafe."""
        raise NotImplementedError

    def gcs_loss_action(self, act: int, landed: bool) -> FailsafeAction:
        """What the GCS failsafe does for action parameter ``act``."""
        raise NotImplementedError

    def offboard_loss_action(self, params: ParamTable) -> FailsafeAction:
        """What the loss of the offboard signal does."""
        return FailsafeAction.HOLD

    sends_ekf_status: bool  # EKF_STATUS_REPORT (ArduPilot dialect) is sent

    def condition_yaw(self, v: Vehicle, p: list[float]) -> int:
        """MAV_CMD_CONDITION_YAW: param1 deg, param2 deg/s, param3 direction, param4
        relative (1) or absolute (0); returns the MAV_RESULT."""
        return M.MAV_RESULT_UNSUPPORTED

    def change_speed(self, v: Vehicle, p: list[float]) -> int:
        """MAV_CMD_DO_CHANGE_SPEED: param1 speed type, param2 m/s; returns the MAV_RESULT."""
        raise NotImplementedError

    echoes_mission_current: bool  # DO_SET_MISSION_CURRENT is followed by MISSION_CURRENT

    def mission_start(self, v: Vehicle, p: list[float]) -> int:
        """MAV_CMD_MISSION_START: param1 first item, param2 last item; the MAV_RESULT."""
        raise NotImplementedError

    def set_mission_current(self, v: Vehicle, p: list[float]) -> int:
        """MAV_CMD_DO_SET_MISSION_CURRENT: param1 sequence, param2 reset; the MAV_RESULT."""
        raise NotImplementedError

    def rc_override_timeout(self, params: ParamTable) -> float:
        """s after which RC_CHANNELS_OVERRIDE lapses (0 never, < 0 overrides ignored)."""
        return 1.0

    def accepts_rc_override(self, msg: Any, params: ParamTable) -> bool:
        """Whether an RC_CHANNELS_OVERRIDE from this sender counts."""
        return True

    def on_rc(self, v: Vehicle, rc: RcInput) -> None:
        """React to freshly overridden RC channels."""

    def on_sticks(self, v: Vehicle, rc: RcInput) -> None:
        """React to a MANUAL_CONTROL."""


class ArduPilot(Flavour):
    """ArduPilot Copter 4.5."""

    name = ARDUPILOT
    autopilot = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    # GCS_Signing.cpp accept_unsigned_callback (besides channel 0, USB)
    unsigned_accepted = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})
    setup_signing_while_armed = True
    param_specs = ARDUPILOT_PARAMS
    bytewise_params = False
    sysid_param = "SYSID_THISMAV"
    battery_capacity_param = "BATT_CAPACITY"
    modes = fm.ARDUPILOT_MODES
    initial_mode = fm.AP_STABILIZE
    land_mode = fm.AP_LAND
    rtl_mode = fm.AP_RTL
    hold_mode = fm.AP_LOITER
    position_mode = fm.AP_LOITER
    capabilities = _CAPS_COMMON | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    sw_version = sw_version(4, 5, 7)
    force_arm = AP_FORCE_ARM
    refused = M.MAV_RESULT_FAILED
    not_flying_result = M.MAV_RESULT_DENIED
    # ArduCopter 4.7 (checked against its SITL): SET_MODE is obeyed without a COMMAND_ACK
    set_mode_ack_command = None
    unknown_set_mode_result = M.MAV_RESULT_FAILED
    free_mode_change_disarmed = False
    # Copter::set_mode ends with gcs().send_message(MSG_HEARTBEAT): in its SITL the
    # HEARTBEAT with the new mode follows the COMMAND_ACK within 1-3 ms
    heartbeat_on_mode_change = True
    unknown_interval_result = M.MAV_RESULT_DENIED
    fixed_interval_messages = frozenset()
    unknown_request_result = M.MAV_RESULT_FAILED
    named_param_index = 65535  # GCS_Param: a value not sent from the list has index -1
    param_type_must_match = False
    echoes_refused_param = False
    protocol_version = None
    armed_text = "Arming motors"
    disarm_flying_text = "Disarm: vehicle is flying"
    low_battery_text = "PreArm: Battery below minimum"
    gcs_failsafe_text = "GCS Failsafe"
    local_frames = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED,
                              M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED})
    setpoint_mode = fm.AP_GUIDED
    setpoint_is_offboard_signal = False
    setpoints_ignored_on_ground = True
    invalid_setpoint_stops = True
    refuses_force = True
    supports_pos_accel = False
    integrates_accel = True
    takeoff_is_guided_target = True
    disarms_on_landing = True
    reposition_long_alt_amsl = False
    requests_data_streams = True
    boot_stages = ARDUPILOT_BOOT
    boot_mav_state = M.MAV_STATE_BOOT
    zeroes_unknown_position = True
    init_resets_mode = True
    prearm_display_text = "PreArm: "

    def boot_refusal_text(self, reason: str) -> str:
        return f"Arm: {reason}"

    def base_flags(self, spec: fm.ModeSpec, manual: bool) -> int:
        flags = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                 | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
        return flags if manual else flags | M.MAV_MODE_FLAG_GUIDED_ENABLED

    def system_state(self, armed: bool, landed: bool) -> int:
        return M.MAV_STATE_STANDBY if landed else M.MAV_STATE_ACTIVE

    def tilt_limit(self, params: ParamTable) -> float:
        return math.radians(clamp(params["ANGLE_MAX"] / 100.0, 1.0, 89.0))

    def default_intervals(self, params: ParamTable) -> dict[int, float]:
        intervals = {M.MAVLINK_MSG_ID_HEARTBEAT: AP_HEARTBEAT_INTERVAL}
        for sr, mids in AP_STREAM_GROUPS.values():
            hz = params[sr]
            for mid in mids:
                intervals[mid] = 1.0 / hz if hz > 0 else 0.0
        return intervals

    def speeds(self, params: ParamTable) -> tuple[float, float, float]:
        return (params["WPNAV_SPEED"] / 100.0, params["WPNAV_SPEED_UP"] / 100.0,
                params["WPNAV_SPEED_DN"] / 100.0)

    def land_speed(self, params: ParamTable, altitude: float, v_dn: float) -> float:
        return params["LAND_SPEED"] / 100.0 if altitude < 10.0 else v_dn

    def rtl_settings(self, params: ParamTable) -> tuple[float, float]:
        return params["RTL_ALT"] / 100.0, params["WPNAV_SPEED"] / 100.0

    def accepts_gcs_heartbeat(self, msg: Any, params: ParamTable) -> bool:
        return bool(msg.get_srcSystem() == int(params["SYSID_MYGCS"]))

    def not_armable_text(self, spec: fm.ModeSpec) -> str:
        return f"Arm: {spec.name} mode not armable"

    def mode_from_command(self, v: Vehicle, base_mode: float, custom: float,
                          sub: float) -> tuple[int | None, int]:
        cm = int(custom)
        if cm in self.modes:
            return cm, M.MAV_RESULT_ACCEPTED
        self.unknown_mode(v, cm)
        return None, M.MAV_RESULT_FAILED

    def unknown_mode(self, v: Vehicle, custom_mode: int) -> None:
        # GCS_MAVLINK::_set_mode_common: the mode number is not one of Copter's
        v.telemetry.statustext(f"No such mode {custom_mode}", M.MAV_SEVERITY_WARNING)

    def takeoff(self, v: Vehicle, p: list[float], frame: int | None) -> int:
        if frame is not None and frame not in _RELATIVE_FRAMES:
            return M.MAV_RESULT_DENIED
        # Copter's do_user_takeoff: refused with FAILED and no STATUSTEXT when disarmed, not
        # in GUIDED, already flying or asked for a height below the current one
        alt = p[6]
        if (not math.isfinite(alt) or not v.armed or v.mode != fm.AP_GUIDED or not v.landed
                or alt <= v.altitude):
            return M.MAV_RESULT_FAILED
        v.start_takeoff(alt)
        return M.MAV_RESULT_ACCEPTED

    def reposition(self, v: Vehicle, ned: tuple[float, float, float], flags: float) -> int:
        if v.mode != fm.AP_GUIDED:
            if not int(flags) & DO_REPOSITION_CHANGE_MODE:
                return M.MAV_RESULT_DENIED
            v.set_mode(fm.AP_GUIDED)
        v.target = Target("pos", [ned[0], ned[1], min(ned[2], MIN_REPOSITION_DEPTH)],
                          stamp=v.sim_time, type_mask=MASK_POSITION)
        return M.MAV_RESULT_ACCEPTED

    def auto_disarm(self, params: ParamTable, was_airborne: bool) -> tuple[float, str]:
        return params["DISARM_DELAY"], "auto disarm"

    def gcs_failsafe(self, params: ParamTable) -> tuple[int, float]:
        return int(params["FS_GCS_ENABLE"]), params["FS_GCS_TIMEOUT"]

    def gcs_loss_action(self, act: int, landed: bool) -> FailsafeAction:
        if landed:
            return FailsafeAction.DISARM
        return AP_GCS_ACTIONS.get(act, FailsafeAction.RTL)

    sends_ekf_status = True

    def condition_yaw(self, v: Vehicle, p: list[float]) -> int:
        angle, rate, direction, relative = p[0], p[1], p[2], p[3]
        if not (0.0 <= angle <= 360.0) or relative not in (0.0, 1.0) or not math.isfinite(rate):
            return M.MAV_RESULT_FAILED
        if relative:
            sign = -1.0 if direction < 0 else 1.0
            yaw = wrap_pi(v.pm.yaw + sign * math.radians(angle))
        else:
            yaw = wrap_pi(math.radians(angle))
        v.set_fixed_yaw(yaw, math.radians(rate) if rate > 0 else YAW_RATE_MAX)
        return M.MAV_RESULT_ACCEPTED

    def change_speed(self, v: Vehicle, p: list[float]) -> int:
        kind, speed = p[0], p[1]
        if not (math.isfinite(speed) and speed > 0) or not v.flight_mode.allows_speed_change():
            return M.MAV_RESULT_FAILED
        axis = {SPEED_AIR: 0, SPEED_GROUND: 0, SPEED_CLIMB: 1, SPEED_DESCENT: 2}.get(int(kind))
        if axis is None or not math.isfinite(kind):
            return M.MAV_RESULT_FAILED
        v.control.speed_override[axis] = speed
        return M.MAV_RESULT_ACCEPTED

    echoes_mission_current = True

    def mission_start(self, v: Vehicle, p: list[float]) -> int:
        # GCS_MAVLINK_Copter::handle_MAV_CMD_MISSION_START: AUTO, the mission started or
        # resumed unless it runs; first / last item are not supported
        if p[0] != 0.0 or p[1] != 0.0:
            return M.MAV_RESULT_DENIED
        result = v.commands.switch_mode(fm.AP_AUTO)
        service = v.missions.service
        if result == M.MAV_RESULT_ACCEPTED and not service.running:
            service.start(v.missions.state())
        return result

    def set_mission_current(self, v: Vehicle, p: list[float]) -> int:
        # GCS_MAVLINK::handle_command_do_set_mission_current: AP_Mission::set_current_cmd;
        # a sequence not in the mission is DENIED (checked against ArduCopter 4.7 SITL)
        ok = finite(p[0]) and v.missions.service.set_current(int(p[0]))
        return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED

    def rc_override_timeout(self, params: ParamTable) -> float:
        return params["RC_OVERRIDE_TIME"]

    def accepts_rc_override(self, msg: Any, params: ParamTable) -> bool:
        # GCS_MAVLINK::handle_rc_channels_override: only from our GCS (SYSID_MYGCS)
        return self.accepts_gcs_heartbeat(msg, params)

    def on_rc(self, v: Vehicle, rc: RcInput) -> None:
        ch = int(v.params["FLTMODE_CH"])
        if not 1 <= ch <= len(rc.override) or not rc.override_live():
            return
        pwm = rc.override[ch - 1]
        if pwm == 0:
            return
        position = mode_switch_position(pwm)
        if position == rc.switch_position:
            return
        rc.switch_position = position
        custom_mode = int(v.params[f"FLTMODE{position}"])
        if custom_mode not in self.modes:
            return
        ok, text = v.set_mode(custom_mode)
        if not ok:
            v.telemetry.statustext(text, M.MAV_SEVERITY_WARNING)


class Px4(Flavour):
    """PX4 1.15 multicopter."""

    name = PX4
    autopilot = M.MAV_AUTOPILOT_PX4
    # signing as PX4 v1.17 does it (v1.16 has none: no SETUP_SIGNING, no MAV_SIGN_CFG):
    # mavlink_sign_control.cpp unsigned_messages; mavlink_receiver refuses SETUP_SIGNING armed
    unsigned_accepted = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS,
                                   M.MAVLINK_MSG_ID_ADSB_VEHICLE, M.MAVLINK_MSG_ID_COLLISION})
    setup_signing_while_armed = False
    param_specs = PX4_PARAMS
    bytewise_params = True
    sysid_param = "MAV_SYS_ID"
    battery_capacity_param = "BAT1_CAPACITY"
    modes = fm.PX4_MODES
    initial_mode = fm.PX4_HOLD
    land_mode = fm.PX4_LAND
    rtl_mode = fm.PX4_RTL
    hold_mode = fm.PX4_HOLD
    position_mode = fm.PX4_POSCTL
    capabilities = (_CAPS_COMMON | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
    sw_version = sw_version(1, 15, 0)
    force_arm = FORCE_DISARM
    refused = M.MAV_RESULT_TEMPORARILY_REJECTED
    not_flying_result = M.MAV_RESULT_TEMPORARILY_REJECTED
    set_mode_ack_command = M.MAV_CMD_DO_SET_MODE
    # commander's DO_SET_MODE: a main mode it does not know changes nothing and is ACCEPTED
    unknown_set_mode_result = M.MAV_RESULT_ACCEPTED
    free_mode_change_disarmed = True  # UserModeIntention: always allowed while disarmed
    heartbeat_on_mode_change = False  # the HEARTBEAT stream keeps its 1 Hz
    unknown_interval_result = M.MAV_RESULT_FAILED
    # MavlinkReceiver::set_message_interval: the HEARTBEAT's interval is not configurable
    fixed_interval_messages = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT})
    unknown_request_result = M.MAV_RESULT_DENIED
    named_param_index = None
    param_type_must_match = True  # MavlinkParametersManager: "param types mismatch"
    echoes_refused_param = True
    protocol_version = 200
    armed_text = "Armed by external command"
    disarm_flying_text = "Disarming denied: not landed"
    low_battery_text = "Arming denied: battery low"
    gcs_failsafe_text = "Failsafe: no GCS connection"
    local_frames = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED})
    setpoint_mode = None
    setpoint_is_offboard_signal = True
    setpoints_ignored_on_ground = False
    invalid_setpoint_stops = False
    refuses_force = False
    supports_pos_accel = True
    integrates_accel = False
    takeoff_is_guided_target = False
    disarms_on_landing = False
    reposition_long_alt_amsl = True
    requests_data_streams = False
    boot_stages = PX4_BOOT
    boot_mav_state = M.MAV_STATE_UNINIT
    zeroes_unknown_position = False
    init_resets_mode = False
    prearm_display_text = ""

    def boot_refusal_text(self, reason: str) -> str:
        return f"Arming denied: {reason}"

    def gains(self, params: ParamTable) -> Gains:
        # mc_pos_control's PositionControl: P on position (linear), PID on velocity (no D
        # here), the vertical integral within +-g
        return Gains(params["MPC_XY_P"], params["MPC_XY_VEL_P_ACC"], params["MPC_XY_VEL_I_ACC"],
                     params["MPC_Z_P"], params["MPC_Z_VEL_P_ACC"], params["MPC_Z_VEL_I_ACC"],
                     position_accel=0.0, integral_max_z=GRAVITY)

    # PX4 main modes whose HEARTBEAT carries MAV_MODE_FLAG_AUTO_ENABLED
    AUTO_MAIN_MODES = (4, 6)

    def base_flags(self, spec: fm.ModeSpec, manual: bool) -> int:
        flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if manual:
            return flags | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        flags |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if (spec.custom_mode >> 16) & 0xFF in self.AUTO_MAIN_MODES:
            flags |= M.MAV_MODE_FLAG_AUTO_ENABLED
        return flags

    def system_state(self, armed: bool, landed: bool) -> int:
        return M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY

    def tilt_limit(self, params: ParamTable) -> float:
        return math.radians(clamp(params["MPC_TILTMAX_AIR"], 1.0, 89.0))

    def default_intervals(self, params: ParamTable) -> dict[int, float]:
        rates = PX4_MODE_RATES.get(int(params["MAV_0_MODE"]), PX4_DEFAULT_RATES)
        return {mid: 1.0 / hz for mid, hz in rates.items()}

    def speeds(self, params: ParamTable) -> tuple[float, float, float]:
        return params["MPC_XY_VEL_MAX"], params["MPC_Z_VEL_MAX_UP"], params["MPC_Z_VEL_MAX_DN"]

    def takeoff_climb_speed(self, params: ParamTable, v_up: float) -> float:
        return min(v_up, params["MPC_TKO_SPEED"])

    def land_speed(self, params: ParamTable, altitude: float, v_dn: float) -> float:
        return params["MPC_LAND_SPEED"]

    def rtl_settings(self, params: ParamTable) -> tuple[float, float]:
        return params["RTL_RETURN_ALT"], params["MPC_XY_CRUISE"]

    def not_armable_text(self, spec: fm.ModeSpec) -> str:
        return f"Arming denied: not in {spec.name}"[:50]

    def mode_from_command(self, v: Vehicle, base_mode: float, custom: float,
                          sub: float) -> tuple[int | None, int]:
        cm = fm.px4_from_set_mode(base_mode, custom, sub)
        return cm, self.unknown_set_mode_result

    def takeoff(self, v: Vehicle, p: list[float], frame: int | None) -> int:
        alt = minimum = v.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(p[6]):
            alt = p[6] - v.home.alt  # PX4: param7 is AMSL
            if alt < minimum:
                # navigator's takeoff: a lower altitude is raised to the minimum, and says so
                v.telemetry.statustext(f"Using minimum takeoff altitude: {minimum:.2f} m",
                                       M.MAV_SEVERITY_CRITICAL)
                alt = minimum
        # PX4 switches to AUTO_TAKEOFF; a disarmed vehicle climbs once armed
        v.takeoff_alt = alt
        v.set_mode(fm.PX4_TAKEOFF)
        return M.MAV_RESULT_ACCEPTED

    def reposition(self, v: Vehicle, ned: tuple[float, float, float], flags: float) -> int:
        v.set_mode(fm.PX4_HOLD)
        v.hold_target = [ned[0], ned[1], min(ned[2], MIN_REPOSITION_DEPTH)]
        return M.MAV_RESULT_ACCEPTED

    def auto_disarm(self, params: ParamTable, was_airborne: bool) -> tuple[float, str]:
        if was_airborne:
            return params["COM_DISARM_LAND"], "auto disarm on land"
        return params["COM_DISARM_PRFLT"], "auto preflight"

    def gcs_failsafe(self, params: ParamTable) -> tuple[int, float]:
        return int(params["NAV_DLL_ACT"]), params["COM_DL_LOSS_T"]

    def gcs_loss_action(self, act: int, landed: bool) -> FailsafeAction:
        return PX4_LINK_LOSS_ACTIONS.get(act, FailsafeAction.HOLD)

    def offboard_loss_action(self, params: ParamTable) -> FailsafeAction:
        return PX4_OFFBOARD_LOSS_ACTIONS.get(int(params["COM_OBL_RC_ACT"]), FailsafeAction.HOLD)

    sends_ekf_status = False

    def change_speed(self, v: Vehicle, p: list[float]) -> int:
        kind, speed = p[0], p[1]
        if math.isfinite(speed) and speed > 0 and int(kind) in (SPEED_AIR, SPEED_GROUND):
            v.control.speed_override[0] = speed  # navigator: the cruise speed of auto modes
        return M.MAV_RESULT_ACCEPTED

    echoes_mission_current = False

    def mission_start(self, v: Vehicle, p: list[float]) -> int:
        # commander's VEHICLE_CMD_MISSION_START: AUTO.MISSION and arm; navigator makes a
        # first item >= 0 the current one
        service = v.missions.service
        if not service.ready():
            v.telemetry.statustext("Mission start denied! No valid mission",
                                   M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_DENIED
        first = p[0]
        if not (math.isfinite(first) and -1 <= first < service.protocol.count()):
            return M.MAV_RESULT_DENIED
        ok, text = v.set_mode(fm.PX4_MISSION)
        if ok and not v.armed:
            text = v.arm_refusal() or ""
            ok = not text
            if ok:
                v.arm()
        if not ok:
            return v.commands.refused(text)
        if first >= 0:
            service.set_current(int(first))
        return M.MAV_RESULT_ACCEPTED

    def set_mission_current(self, v: Vehicle, p: list[float]) -> int:
        # navigator's VEHICLE_CMD_DO_SET_MISSION_CURRENT: param1 >= -1 (-1 keeps the
        # current item), param2 a MAV_BOOL; FAILED for a sequence not in the mission
        seq, reset = p[0], p[1]
        if not (finite(seq, reset) and seq >= -1 and reset in (0.0, 1.0)):
            return M.MAV_RESULT_DENIED
        service = v.missions.service
        ok = service.ready() if seq == -1 else service.set_current(int(seq))
        return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED

    def on_sticks(self, v: Vehicle, rc: RcInput) -> None:
        bits = int(v.params["COM_RC_OVERRIDE"])
        main = (v.mode >> 16) & 0xFF
        overridable = ((main == PX4_AUTO_MAIN and bits & PX4_OVERRIDE_AUTO)
                       or (main == PX4_OFFBOARD_MAIN and bits & PX4_OVERRIDE_OFFBOARD))
        if v.armed and overridable and rc.deflection() > v.params["COM_RC_STICK_OV"]:
            v.set_mode(fm.PX4_POSCTL)
            v.telemetry.statustext("Pilot took over position control using sticks",
                                   M.MAV_SEVERITY_INFO)


_BY_NAME: dict[str, Flavour] = {ARDUPILOT: ArduPilot(), PX4: Px4()}


def flavour_named(name: str) -> Flavour:
    """The flavour object for ``"ardupilot"`` or ``"px4"``; ValueError otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"flavour must be one of {FLAVOURS}, got {name!r}") from None

