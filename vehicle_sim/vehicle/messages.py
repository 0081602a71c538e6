"""Handlers of the incoming messages that are neither commands, setpoints, parameters
nor missions: HEARTBEAT (GCS failsafe), TIMESYNC, SET_MODE, REQUEST_DATA_STREAM."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.vehicle.streams import AP_STREAM_GROUPS

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

M = mavlink
MAX_STREAM_RATE = 50  # Hz: REQUEST_DATA_STREAM rates are capped here


class MessageHandlers:
    """The small handlers of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle

    def on_heartbeat(self, msg: Any) -> None:
        """A GCS HEARTBEAT (from SYSID_MYGCS on ArduPilot) feeds the GCS failsafe."""
        v = self.v
        if msg.type != M.MAV_TYPE_GCS or not v.flavour.accepts_gcs_heartbeat(msg, v.params):
            return
        v.failsafes.gcs_heartbeat(v.now)

    def on_timesync(self, msg: Any) -> None:
        """TIMESYNC request (tc1 = 0): answered with the boot time in ns."""
        if msg.tc1 == 0:
            v = self.v
            v.telemetry.mav.timesync_send(int((v.now - v.boot) * 1e9), msg.ts1)

    def on_set_mode(self, msg: Any) -> None:
        """SET_MODE (legacy): custom_mode switched and acknowledged the flavour's way."""
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return
        v = self.v
        f = v.flavour
        cm = msg.custom_mode
        if cm in f.modes:
            result = v.commands.switch_mode(cm)
        else:
            f.unknown_mode(v, cm)
            result = f.unknown_set_mode_result
        if f.set_mode_ack_command is not None:
            v.telemetry.ack(msg, f.set_mode_ack_command, result)

    def on_request_data_stream(self, msg: Any) -> None:
        """REQUEST_DATA_STREAM: sets the SR0_* rate of one group or all (ArduPilot)."""
        v = self.v
        if not v.flavour.requests_data_streams:
            return
        rate = msg.req_message_rate if msg.start_stop else 0
        ids = list(AP_STREAM_GROUPS) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL \
            else [msg.req_stream_id]
        for sid in ids:
            if sid in AP_STREAM_GROUPS:
                v.params.set(AP_STREAM_GROUPS[sid][0], min(rate, MAX_STREAM_RATE))
        v.streams.reset(v.now)
