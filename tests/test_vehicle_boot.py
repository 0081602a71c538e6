"""The vehicle's boot (vehicle_sim.vehicle.boot): not armable for SIM_BOOT_TIME s, with the
firmware's STATUSTEXTs, HEARTBEAT state, GPS fix, EKF flags, SYS_STATUS bits and refusals."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import Rig

from vehicle_sim import Vehicle
from vehicle_sim.cli import build_parser, config_from_args
from vehicle_sim.fleet import DEFAULT_HOME

M = mavlink
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK


def _latest(rig: Rig, kind: str, msg_id: int) -> object:
    rig.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
    return [m for m in rig.received() if m.get_type() == kind][-1]


def _signals(rig: Rig) -> tuple[int, int, int, bool]:
    """(HEARTBEAT system_status, GPS fix type, EKF flags, SYS_STATUS pre-arm bit healthy)."""
    hb = rig.heartbeat()
    gps = _latest(rig, "GPS_RAW_INT", M.MAVLINK_MSG_ID_GPS_RAW_INT)
    ekf = _latest(rig, "EKF_STATUS_REPORT", M.MAVLINK_MSG_ID_EKF_STATUS_REPORT)
    ss = _latest(rig, "SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS)
    return (hb.system_status, gps.fix_type, ekf.flags,
            bool(ss.onboard_control_sensors_health & PREARM))


def test_ardupilot_boot_refuses_arming_with_copters_texts_until_the_boot_time() -> None:
    rig = Rig("ardupilot", boot_time=10.0)
    rig.gcs_heartbeat()
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED  # GUIDED
    assert rig.command(ARM, 1) == M.MAV_RESULT_FAILED
    assert "Arm: System not initialised" in rig.texts()
    state, fix, flags, prearm = _signals(rig)
    assert state == M.MAV_STATE_BOOT and fix < 3 and flags & M.EKF_UNINITIALIZED and not prearm
    gpi = _latest(rig, "GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert (gpi.lat, gpi.lon) == (0, 0)
    rig.run(1.0)  # the init ends: "ArduPilot Ready", and the mode set during it is undone
    assert "ArduPilot Ready" in rig.texts() and rig.v.mode_name == "STABILIZE"
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
    rig.run(2.0)
    assert rig.command(ARM, 1) == M.MAV_RESULT_FAILED
    assert "Arm: Need Position Estimate" in rig.texts()
    rig.run(2.0)  # 5 s: the GPS is there, the EKF still without home
    state, fix, flags, prearm = _signals(rig)
    assert state == M.MAV_STATE_STANDBY and fix == 3 and not prearm
    assert flags & M.EKF_CONST_POS_MODE
    gpi = _latest(rig, "GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert gpi.lat != 0
    assert rig.command(ARM, 1) == M.MAV_RESULT_FAILED
    assert "Arm: AHRS: waiting for home" in rig.texts()
    rig.run(5.1)  # booted: STABILIZE arms, GUIDED still needs the EKF's GPS position
    assert rig.command(ARM, 1) == M.MAV_RESULT_FAILED
    assert "Arm: Need Position Estimate" in rig.texts()
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 0) == M.MAV_RESULT_ACCEPTED  # STABILIZE
    assert _signals(rig)[3]
    assert rig.command(ARM, 1) == M.MAV_RESULT_ACCEPTED and rig.v.armed
    rig.command(ARM, 0)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
    rig.run(9.0)  # the EKF uses the GPS at 1.8 x the boot time
    assert "EKF3 IMU0 is using GPS" in rig.texts()
    flags = _signals(rig)[2]
    assert flags & M.EKF_POS_HORIZ_ABS and not flags & M.EKF_CONST_POS_MODE
    assert rig.command(ARM, 1) == M.MAV_RESULT_ACCEPTED


def test_px4_boot_refuses_arming_temporarily_and_sends_no_position_before_its_estimate() -> None:
    rig = Rig("px4", boot_time=4.0)
    rig.gcs_heartbeat()
    assert rig.command(ARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Arming denied: Resolve system health failures firs" in rig.texts()
    assert rig.heartbeat().system_status == M.MAV_STATE_UNINIT
    rig.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert not [m for m in rig.received() if m.get_type() == "GLOBAL_POSITION_INT"]
    assert _latest(rig, "GPS_RAW_INT", M.MAVLINK_MSG_ID_GPS_RAW_INT).fix_type == 3  # SIH
    rig.run(3.0)
    assert _latest(rig, "GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT).lat != 0
    assert rig.heartbeat().system_status == M.MAV_STATE_STANDBY
    assert not _latest(rig, "SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS) \
        .onboard_control_sensors_health & PREARM
    assert rig.command(ARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    rig.run(1.1)
    assert _latest(rig, "SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS) \
        .onboard_control_sensors_health & PREARM
    assert rig.command(ARM, 1) == M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_no_boot_is_armable_at_once_without_stage_texts(flavour: str) -> None:
    rig = Rig(flavour, boot_time=0.0)
    rig.gcs_heartbeat()
    if flavour == "ardupilot":
        assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED
    assert rig.command(ARM, 1) == M.MAV_RESULT_ACCEPTED
    rig.run(1.0)
    assert not [t for t in rig.texts() if "EKF3" in t or "Ready" in t]


def test_default_boot_times_are_the_firmwares() -> None:
    assert Vehicle(1, "ardupilot", DEFAULT_HOME).params["SIM_BOOT_TIME"] == 23.0
    assert Vehicle(1, "px4", DEFAULT_HOME).params["SIM_BOOT_TIME"] == 5.0
    assert Vehicle(1, "px4", DEFAULT_HOME).arm_refusal() is not None


def test_ardupilot_shows_the_failing_check_every_30_s_while_booting() -> None:
    rig = Rig("ardupilot", boot_time=80.0)
    shown: list[tuple[int, str]] = []
    for second in range(61):
        rig.gcs_heartbeat()  # a GCS that stays: the vehicle keeps answering it
        rig.run(1.0)
        shown += [(second, t) for t in rig.texts() if t.startswith("PreArm:")]
    assert [t for _, t in shown] == ["PreArm: Need Position Estimate",
                                     "PreArm: AHRS: waiting for home"]
    assert shown[0][0] >= 29 and shown[1][0] - shown[0][0] in (29, 30, 31)


def test_boot_time_option_sets_the_parameter_and_refuses_two_values() -> None:
    parser = build_parser()
    cfg = config_from_args(parser.parse_args(["--count", "1", "--base-port", "20000",
                                              "--boot-time", "3"]))
    assert cfg.params["SIM_BOOT_TIME"] == 3.0
    with pytest.raises(ValueError, match="boot time once"):
        config_from_args(parser.parse_args(["--count", "1", "--base-port", "20000",
                                            "--boot-time", "3", "--param", "SIM_BOOT_TIME=1"]))
    with pytest.raises(SystemExit):
        parser.parse_args(["--count", "1", "--base-port", "20000", "--boot-time", "-1"])
