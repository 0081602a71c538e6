"""CONDITION_YAW, DO_CHANGE_SPEED, setpoint yaw / yaw rate, and the telemetry tools wait
for (EKF_STATUS_REPORT, SYS_STATUS health, HOME_POSITION, RC_CHANNELS), in process."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import Rig

from vehicle_sim import modes as fm

ACCEPTED, FAILED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_FAILED
DENIED = mavlink.MAV_RESULT_DENIED
POS_YAW = 0xDF8 & ~0x400  # position and yaw
VEL_YAW_RATE = 0xDC7 & ~0x800  # velocity and yaw rate


def _yaw_error(v: object, yaw: float) -> float:
    return abs(math.remainder(v.pm.yaw - yaw, 2 * math.pi))  # type: ignore[attr-defined]


def test_condition_yaw_in_guided_absolute_and_relative() -> None:
    rig = Rig("ardupilot")
    rig.take_off()
    assert rig.command(mavlink.MAV_CMD_CONDITION_YAW, 90, 45, 1, 0) == ACCEPTED
    rig.run(1.0)
    assert 0.3 < rig.v.pm.yaw < math.radians(90) - 0.1  # turning at up to 45 deg/s
    rig.run(3.0)
    assert _yaw_error(rig.v, math.radians(90)) < 0.05
    assert rig.command(mavlink.MAV_CMD_CONDITION_YAW, 30, 0, -1, 1) == ACCEPTED
    rig.run(3.0)
    assert _yaw_error(rig.v, math.radians(60)) < 0.05
    assert rig.command(mavlink.MAV_CMD_CONDITION_YAW, 400, 0, 1, 0) == FAILED
    assert rig.command(mavlink.MAV_CMD_CONDITION_YAW, 10, 0, 1, 0.5) == FAILED


def test_px4_answers_condition_yaw_unsupported() -> None:
    rig = Rig("px4")
    assert rig.command(mavlink.MAV_CMD_CONDITION_YAW, 90) == mavlink.MAV_RESULT_UNSUPPORTED


def test_do_change_speed_limits_guided_and_is_refused_elsewhere() -> None:
    rig = Rig("ardupilot")
    rig.take_off()
    assert rig.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1) == ACCEPTED
    rig.setpoint(0xDF8, pos=(40.0, 0.0, -3.0))
    rig.run(6.0)
    assert 1.7 < rig.v.velocity_ned[0] < 2.3
    assert rig.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -1.0) == FAILED
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, fm.AP_LOITER) == ACCEPTED
    assert rig.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0) == FAILED
    px4 = Rig("px4")
    assert px4.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0) == ACCEPTED


def test_setpoint_yaw_and_yaw_rate_respect_the_ignore_bits() -> None:
    for flavour in ("ardupilot", "px4"):
        rig = Rig(flavour)
        rig.take_off()
        if flavour == "px4":
            rig.setpoint(POS_YAW, pos=(0.0, 0.0, -3.0), yaw=1.0)
            assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == ACCEPTED
        for _ in range(30):
            rig.setpoint(POS_YAW, pos=(0.0, 0.0, -3.0), yaw=1.0)
            rig.run(0.1)
        assert _yaw_error(rig.v, 1.0) < 0.05, flavour
        for _ in range(20):  # yaw given but ignored: the heading stays
            rig.setpoint(0xDF8, pos=(0.0, 0.0, -3.0), yaw=-2.0)
            rig.run(0.1)
        assert _yaw_error(rig.v, 1.0) < 0.05, flavour
        before = rig.v.pm.yaw
        for _ in range(10):
            rig.setpoint(VEL_YAW_RATE, vel=(0.0, 0.0, 0.0), yaw_rate=0.5)
            rig.run(0.1)
        assert 0.35 < math.remainder(rig.v.pm.yaw - before, 2 * math.pi) < 0.6, flavour


def test_ekf_status_report_turns_healthy_and_streams_in_extra3() -> None:
    rig = Rig("ardupilot", boot_time=1.0)
    rig.gcs_heartbeat()
    assert rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 193) == ACCEPTED
    early = [m for m in rig.received() if m.get_type() == "EKF_STATUS_REPORT"]
    rig.send(mavlink.MAVLink_request_data_stream_message(
        7, 1, mavlink.MAV_DATA_STREAM_EXTRA3, 2, 1))
    rig.run(3.0)  # the EKF uses the GPS at 1.8 x the boot time, as ArduCopter's
    reports = [m for m in rig.received() if m.get_type() == "EKF_STATUS_REPORT"]
    assert len(reports) >= 3
    assert early and not early[0].flags & mavlink.EKF_PRED_POS_HORIZ_ABS
    good = reports[-1].flags
    # DroneKit's is_armable and ekf_ok
    assert good & mavlink.EKF_PRED_POS_HORIZ_ABS and good & mavlink.EKF_POS_HORIZ_ABS
    assert not good & mavlink.EKF_CONST_POS_MODE
    assert Rig("px4").command(mavlink.MAV_CMD_REQUEST_MESSAGE, 193) == DENIED


def test_sys_status_health_bits() -> None:
    rig = Rig("ardupilot", boot_time=1.0)
    rig.gcs_heartbeat()
    rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 1)
    early = [m for m in rig.received() if m.get_type() == "SYS_STATUS"][-1]
    assert not early.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_AHRS
    assert not early.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    rig.run(2.0)
    rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 1)
    ss = [m for m in rig.received() if m.get_type() == "SYS_STATUS"][-1]
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert ss.onboard_control_sensors_present & prearm
    assert ss.onboard_control_sensors_health == ss.onboard_control_sensors_present
    rig.v.battery.soc = 0.01
    rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 1)
    low = [m for m in rig.received() if m.get_type() == "SYS_STATUS"][-1]
    assert not low.onboard_control_sensors_health & prearm
    assert not low.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY


def test_get_home_position_and_rc_channels() -> None:
    for flavour in ("ardupilot", "px4"):
        rig = Rig(flavour)
        rig.gcs_heartbeat()
        rig.received()
        assert rig.command(mavlink.MAV_CMD_GET_HOME_POSITION) == ACCEPTED
        home = [m for m in rig.received() if m.get_type() == "HOME_POSITION"][-1]
        assert home.latitude == round(rig.v.home.lat * 1e7)
        assert rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 65) == ACCEPTED
        rc = [m for m in rig.received() if m.get_type() == "RC_CHANNELS"][-1]
        assert rc.chancount == 8 and rc.chan3_raw == 1000 and rc.chan1_raw == 1500


def test_px4_raises_a_low_takeoff_altitude_and_says_so() -> None:
    rig = Rig("px4")
    rig.gcs_heartbeat()
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    rig.received()
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6),
                       rig.v.home.alt + 1.0) == ACCEPTED
    rig.run(0.1)
    assert rig.v.takeoff_alt == rig.v.params["MIS_TAKEOFF_ALT"]
    assert any("minimum takeoff altitude" in t for t in rig.texts())
