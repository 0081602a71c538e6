"""vehicle_sim answers as the firmware does where ``bench conformance`` found it did not
(ArduCopter 4.7 and PX4 1.16 SITL): unknown modes, SET_MODE acks, PX4's mode changes while
disarmed, interval and request refusals, PROTOCOL_VERSION, PARAM_SET refusals and the
by-name parameter index, ArduCopter's takeoff refusals, texts and stream groups."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import SYSID, Rig

from vehicle_sim.modes import AP_GUIDED, AP_LAND, PX4_HOLD, PX4_OFFBOARD

M = mavlink
ACCEPTED, FAILED, DENIED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_FAILED, M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REAL32, INT32 = M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32


def _of(msgs: list, mtype: str) -> list:
    return [m for m in msgs if m.get_type() == mtype]


def _param_set(rig: Rig, name: str, value: float, ptype: int) -> list:
    rig.send(M.MAVLink_param_set_message(SYSID, 1, name.encode(), value, ptype))
    return rig.received()


def test_ardupilot_unknown_mode_says_no_such_mode() -> None:
    rig = Rig("ardupilot")
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 99) == FAILED
    assert "No such mode 99" in rig.texts()
    # SET_MODE: obeyed, never acknowledged (ArduCopter 4.7)
    rig.send(M.MAVLink_set_mode_message(SYSID, CUSTOM, 99))
    got = rig.received()
    assert not _of(got, "COMMAND_ACK")
    assert [m.text for m in _of(got, "STATUSTEXT")] == ["No such mode 99"]
    rig.send(M.MAVLink_set_mode_message(SYSID, CUSTOM, AP_GUIDED))
    assert not _of(rig.received(), "COMMAND_ACK") and rig.v.mode == AP_GUIDED


def test_px4_unknown_main_mode_is_accepted_and_changes_nothing() -> None:
    rig = Rig("px4")
    before = rig.v.mode
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 99) == ACCEPTED
    assert rig.texts() == [] and rig.v.mode == before
    rig.send(M.MAVLink_set_mode_message(SYSID, CUSTOM, 99 << 16))
    acks = _of(rig.received(), "COMMAND_ACK")
    assert [(a.command, a.result) for a in acks] == [(M.MAV_CMD_DO_SET_MODE, ACCEPTED)]
    assert rig.v.mode == before


def test_px4_enters_offboard_disarmed_without_a_signal_but_does_not_arm() -> None:
    rig = Rig("px4")
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 6) == ACCEPTED
    rig.run(2.0)  # no failsafe while disarmed: it stays in OFFBOARD
    assert rig.v.mode == PX4_OFFBOARD and not rig.v.failsafes.offboard_failsafe
    rig.received()
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == REJECTED
    assert not rig.v.armed
    # armed, the signal is needed to enter OFFBOARD again
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 4, 3) == ACCEPTED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, 6) == REJECTED
    assert rig.v.mode == PX4_HOLD


@pytest.mark.parametrize(("flavour", "heartbeat", "unknown"),
                         [("ardupilot", ACCEPTED, DENIED), ("px4", FAILED, FAILED)])
def test_set_message_interval_refusals(flavour: str, heartbeat: int, unknown: int) -> None:
    rig = Rig(flavour)
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 5e5) == heartbeat
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12999, 1e5) == unknown
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 1e5) == ACCEPTED


def test_protocol_version_from_px4_only() -> None:
    ap = Rig("ardupilot")
    assert ap.command(M.MAV_CMD_REQUEST_MESSAGE, 300) == FAILED
    assert ap.command(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1) == UNSUPPORTED
    assert ap.command(M.MAV_CMD_REQUEST_MESSAGE, 12999) == FAILED
    px4 = Rig("px4")
    assert px4.command(M.MAV_CMD_REQUEST_MESSAGE, 12999) == DENIED
    for command, params in ((M.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,)),
                            (M.MAV_CMD_REQUEST_MESSAGE, (300,))):
        px4.received()
        assert px4.command(command, *params) == ACCEPTED
        answers = _of(px4.received(), "UNKNOWN_300")  # pymavlink's dialect lacks it
        assert len(answers) == 1
        buf = bytes(answers[0].get_msgbuf())
        payload = buf[10:10 + buf[1]] + bytes(22)  # MAVLink 2 drops trailing zeros
        assert struct.unpack("<HHH", payload[:6]) == (200, 100, 200)
    # the frame's checksum is PROTOCOL_VERSION's: a parser that knows it accepts it
    frame = bytes(answers[0].get_msgbuf())
    crc = M.x25crc(frame[1:-2])
    crc.accumulate(struct.pack("B", 217))
    assert struct.unpack("<H", frame[-2:])[0] == crc.crc


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_param_set_of_an_unknown_name_is_silent_and_counted(flavour: str) -> None:
    rig = Rig(flavour)
    assert _param_set(rig, "NO_SUCH_PARAM", 1.0, REAL32) == []
    rig.send(M.MAVLink_param_request_read_message(SYSID, 1, b"NO_SUCH_PARAM", -1))
    assert rig.received() == []
    assert rig.v.stats.params_refused == 1


def test_px4_ignores_a_param_set_of_the_wrong_type_ardupilot_does_not() -> None:
    px4 = Rig("px4")
    assert _param_set(px4, "COM_DL_LOSS_T", 12.0, REAL32) == []  # an INT32 parameter
    assert px4.v.params["COM_DL_LOSS_T"] == 10 and px4.v.stats.params_refused == 1
    ap = Rig("ardupilot")
    echo = _of(_param_set(ap, "FS_GCS_TIMEOUT", 6.0, INT32), "PARAM_VALUE")
    assert echo[0].param_value == 6.0 and echo[0].param_type == REAL32
    assert ap.v.params["FS_GCS_TIMEOUT"] == 6.0


def test_nan_param_set_is_refused_silently_or_with_the_kept_value() -> None:
    ap = Rig("ardupilot")
    assert _param_set(ap, "WPNAV_SPEED", math.nan, REAL32) == []
    assert ap.v.params["WPNAV_SPEED"] == 1000.0 and ap.v.stats.params_refused == 1
    px4 = Rig("px4")
    echo = _of(_param_set(px4, "MPC_XY_CRUISE", math.nan, REAL32), "PARAM_VALUE")
    assert [m.param_value for m in echo] == [5.0] and px4.v.params["MPC_XY_CRUISE"] == 5.0


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_param_index_of_an_answer_by_name(flavour: str) -> None:
    rig = Rig(flavour)
    name = "GUID_TIMEOUT" if flavour == "ardupilot" else "MIS_TAKEOFF_ALT"
    own = rig.v.params.index(name)
    named = 65535 if flavour == "ardupilot" else own
    rig.send(M.MAVLink_param_request_read_message(SYSID, 1, name.encode(), -1))
    assert [m.param_index for m in _of(rig.received(), "PARAM_VALUE")] == [named]
    assert [m.param_index for m in _of(_param_set(rig, name, 4.0, REAL32), "PARAM_VALUE")] \
        == [named]
    rig.send(M.MAVLink_param_request_read_message(SYSID, 1, b"", own))
    assert [m.param_index for m in _of(rig.received(), "PARAM_VALUE")] == [own]


def test_ardupilot_takeoff_refusals_say_nothing_and_mode_refusal_names_the_mode() -> None:
    rig = Rig("ardupilot")
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, AP_GUIDED) == ACCEPTED
    rig.received()
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == FAILED  # disarmed
    assert rig.texts() == []
    assert rig.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, AP_LAND) == ACCEPTED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED
    assert "Arm: LAND mode not armable" in rig.texts()


def test_ardupilot_extended_status_group_and_capabilities() -> None:
    rig = Rig("ardupilot")
    rig.send(M.MAVLink_request_data_stream_message(SYSID, 1, M.MAV_DATA_STREAM_ALL, 4, 1))
    rig.run(1.5)
    types = {m.get_type() for m in rig.received()}
    assert {"SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT", "GLOBAL_POSITION_INT"} <= types
    assert not types & {"EXTENDED_SYS_STATE", "POSITION_TARGET_LOCAL_NED"}
    assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED
    version = _of(rig.received(), "AUTOPILOT_VERSION")[0]
    assert not version.capabilities & (M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                                       | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
