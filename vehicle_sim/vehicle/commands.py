"""The command protocol: COMMAND_LONG / COMMAND_INT and the table MAV_CMD -> handler.

Every handler takes ``(msg, params, frame)`` -- params 1..7 as floats (COMMAND_INT's x, y
in degrees for global frames), ``frame`` None for COMMAND_LONG -- and returns the
MAV_RESULT to acknowledge, or None when it sent its own COMMAND_ACK (a command answered
with a message acknowledges first). A command not in :attr:`CommandTable.table` is
answered UNSUPPORTED, as both autopilots do. Adding a command: one method, one entry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.vehicle.flavour import FORCE_DISARM
from vehicle_sim.vehicle.protocol_version import PROTOCOL_VERSION_ID, ProtocolVersionMessage
from vehicle_sim.vehicle.reboot import answer_reboot
from vehicle_sim.vehicle.state import finite

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink
Handler = Callable[[Any, list[float], "int | None"], "int | None"]

GLOBAL_FRAMES = frozenset({
    M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
AMSL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
ARM, DISARM = 1.0, 0.0  # MAV_CMD_COMPONENT_ARM_DISARM param1
MIN_PROTOCOL_VERSION = 100  # PROTOCOL_VERSION.min_version: MAVLink 1 understood too


class CommandTable:
    """The commands one vehicle answers."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.table: dict[int, Handler] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_DO_SET_MODE: self.do_set_mode,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_autopilot_capabilities,
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: self.request_protocol_version,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_CONDITION_YAW: self.condition_yaw,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_GET_HOME_POSITION: self.get_home_position,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self.reboot,
        }

    # ------------------------------------------------------------ wire
    def on_command_long(self, msg: Any) -> None:
        """COMMAND_LONG: run it and acknowledge."""
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._run(msg, msg.command, p, None)

    def on_command_int(self, msg: Any) -> None:
        """COMMAND_INT: x, y in degE7 for global frames (else as given); z in the frame."""
        frame = msg.frame
        if frame in GLOBAL_FRAMES:
            x, y = msg.x / 1e7, msg.y / 1e7
        else:
            x, y = float(msg.x), float(msg.y)
        p = [msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z]
        self._run(msg, msg.command, p, frame)

    def _run(self, msg: Any, cmd: int, p: list[float], frame: int | None) -> None:
        handler = self.table.get(cmd)
        result = M.MAV_RESULT_UNSUPPORTED if handler is None else handler(msg, p, frame)
        if result is not None:
            self.v.telemetry.ack(msg, cmd, result)

    def refused(self, text: str | None = None) -> int:
        """The flavour's MAV_RESULT for a refusal, with its STATUSTEXT (critical)."""
        if text:
            self.v.telemetry.statustext(text, M.MAV_SEVERITY_CRITICAL)
        return self.v.flavour.refused

    def switch_mode(self, custom_mode: int) -> int:
        """Switch mode as a command does; the MAV_RESULT."""
        ok, text = self.v.set_mode(custom_mode)
        return M.MAV_RESULT_ACCEPTED if ok else self.refused(text)

    # ------------------------------------------------------------ handlers
    def arm_disarm(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 force magic."""
        v = self.v
        f = v.flavour
        if p[0] == ARM:
            if v.armed:
                return M.MAV_RESULT_ACCEPTED
            reason = None if p[1] == f.force_arm else v.arm_refusal()
            if reason is not None:
                return self.refused(reason)
            v.arm()
            return M.MAV_RESULT_ACCEPTED
        if p[0] == DISARM:
            if not v.armed:
                return M.MAV_RESULT_ACCEPTED
            if p[1] != FORCE_DISARM and not v.landed:
                return self.refused(f.disarm_flying_text)
            v.disarm("command")
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def do_set_mode(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_DO_SET_MODE: param1 base_mode, param2 custom (PX4: main), param3 sub."""
        if not finite(p[0], p[1]):
            return M.MAV_RESULT_DENIED
        if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_UNSUPPORTED
        cm, result = self.v.flavour.mode_from_command(self.v, p[0], p[1], p[2])
        return result if cm is None else self.switch_mode(cm)

    def takeoff(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_NAV_TAKEOFF: param7 altitude (the flavour's reference)."""
        return self.v.flavour.takeoff(self.v, p, frame)

    def land(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_NAV_LAND: switch to the flavour's LAND mode."""
        return self.switch_mode(self.v.flavour.land_mode)

    def return_to_launch(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH: switch to the flavour's RTL mode."""
        return self.switch_mode(self.v.flavour.rtl_mode)

    def set_message_interval(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval µs; a message
        whose interval is fixed is FAILED, one that cannot be streamed the flavour's way."""
        v = self.v
        if not finite(p[0], p[1]) or int(p[0]) in v.flavour.fixed_interval_messages:
            return M.MAV_RESULT_FAILED
        ok = v.streams.set_interval(int(p[0]), p[1], v.now)
        return M.MAV_RESULT_ACCEPTED if ok else v.flavour.unknown_interval_result

    def get_message_interval(self, msg: Any, p: list[float], frame: int | None) -> int | None:
        """MAV_CMD_GET_MESSAGE_INTERVAL: ACK, then MESSAGE_INTERVAL (µs, -1 off)."""
        v = self.v
        mid = int(p[0]) if finite(p[0]) else -1
        if mid not in v.telemetry.senders:
            return M.MAV_RESULT_FAILED
        iv = v.streams.interval(mid)
        v.telemetry.ack(msg, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_RESULT_ACCEPTED)
        v.telemetry.mav.message_interval_send(mid, round(iv * 1e6) if iv > 0 else -1)
        return None

    def request_message(self, msg: Any, p: list[float], frame: int | None) -> int | None:
        """MAV_CMD_REQUEST_MESSAGE: param1 message id; ACK, then the message (one it cannot
        send is refused the flavour's way)."""
        v = self.v
        mid = int(p[0]) if finite(p[0]) else -1
        if mid == PROTOCOL_VERSION_ID:
            return self.request_protocol_version(msg, p, frame, M.MAV_CMD_REQUEST_MESSAGE)
        sender = v.telemetry.senders.get(mid)
        if sender is None:
            return v.flavour.unknown_request_result
        v.telemetry.ack(msg, M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED)
        sender()
        return None

    def request_autopilot_capabilities(self, msg: Any, p: list[float],
                                       frame: int | None) -> int | None:
        """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: ACK, then AUTOPILOT_VERSION."""
        v = self.v
        v.telemetry.ack(msg, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_RESULT_ACCEPTED)
        v.telemetry.send_autopilot_version()
        return None

    def request_protocol_version(self, msg: Any, p: list[float], frame: int | None,
                                 command: int = M.MAV_CMD_REQUEST_PROTOCOL_VERSION,
                                 ) -> int | None:
        """MAV_CMD_REQUEST_PROTOCOL_VERSION (or REQUEST_MESSAGE 300): ACK, then
        PROTOCOL_VERSION where the flavour sends it (PX4); ArduPilot refuses (UNSUPPORTED,
        REQUEST_MESSAGE: its unknown-message result)."""
        v = self.v
        version = v.flavour.protocol_version
        if version is None:
            return (M.MAV_RESULT_UNSUPPORTED if command == M.MAV_CMD_REQUEST_PROTOCOL_VERSION
                    else v.flavour.unknown_request_result)
        v.telemetry.ack(msg, command, M.MAV_RESULT_ACCEPTED)
        v.telemetry.mav.send(ProtocolVersionMessage(version, MIN_PROTOCOL_VERSION, version))
        return None

    def reposition(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_DO_REPOSITION: param2 flags, param5/6 lat/lon deg, param7 altitude."""
        v = self.v
        if not v.armed or v.landed:
            v.telemetry.statustext("Reposition: vehicle not flying")
            return v.flavour.not_flying_result
        lat, lon, alt = p[4], p[5], p[6]
        if not finite(lat, lon) or abs(lat) > 90 or abs(lon) > 180:
            return M.MAV_RESULT_DENIED
        if not math.isfinite(alt):
            alt_amsl = v.home.alt - v.pm.pos[2]
        elif frame in AMSL_FRAMES or (frame is None and v.flavour.reposition_long_alt_amsl):
            alt_amsl = alt
        else:
            alt_amsl = v.home.alt + alt
        return v.flavour.reposition(v, v.home.to_ned(lat, lon, alt_amsl), p[1])

    def condition_yaw(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_CONDITION_YAW: param1 heading deg, param2 deg/s, param3 direction,
        param4 relative (1) / absolute (0); the flavour decides."""
        return self.v.flavour.condition_yaw(self.v, p)

    def change_speed(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_DO_CHANGE_SPEED: param1 speed type, param2 speed m/s."""
        return self.v.flavour.change_speed(self.v, p)

    def get_home_position(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_GET_HOME_POSITION: HOME_POSITION, then the ACK."""
        self.v.telemetry.send_home_position()
        return M.MAV_RESULT_ACCEPTED

    def mission_start(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_MISSION_START: param1 first item, param2 last item; the flavour decides."""
        return self.v.flavour.mission_start(self.v, p)

    def set_mission_current(self, msg: Any, p: list[float], frame: int | None) -> int | None:
        """MAV_CMD_DO_SET_MISSION_CURRENT: param1 sequence, param2 reset (1); ACK, then
        MISSION_CURRENT where the flavour volunteers it (ArduPilot)."""
        v = self.v
        result = v.flavour.set_mission_current(v, p)
        if result != M.MAV_RESULT_ACCEPTED or not v.flavour.echoes_mission_current:
            return result
        v.telemetry.ack(msg, M.MAV_CMD_DO_SET_MISSION_CURRENT, result)
        v.missions.send_mission_current()
        return None

    def reboot(self, msg: Any, p: list[float], frame: int | None) -> int:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: param1 1 (or 3) restarts the autopilot after
        the ACK, refused while armed (:mod:`vehicle_sim.vehicle.reboot`)."""
        return answer_reboot(self.v, p[0])
