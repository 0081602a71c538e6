"""Failsafe and clock faults found in review (issue 9 item 6), on an in-process vehicle."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import SYSID, Rig

from vehicle_sim import modes as fm

OFFBOARD_VEL = 0xDC7  # velocity only


def _offboard(rig: Rig) -> None:
    rig.take_off()
    for _ in range(5):
        rig.setpoint(OFFBOARD_VEL)
        rig.run(0.1)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED


def test_offboard_failsafe_clears_when_the_signal_returns() -> None:
    rig = Rig("px4")
    _offboard(rig)
    rig.run(1.5)  # no setpoints for longer than COM_OF_LOSS_T
    hb = rig.heartbeat()
    assert hb.custom_mode == fm.PX4_POSCTL and hb.system_status == mavlink.MAV_STATE_CRITICAL
    for _ in range(5):
        rig.setpoint(OFFBOARD_VEL)
        rig.run(0.1)
    hb = rig.heartbeat()
    assert hb.custom_mode == fm.PX4_POSCTL  # the failsafe action is not undone
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE


def _offboard_loss_at_speed(rig: Rig, vx: float) -> None:
    """Fly OFFBOARD at ``vx`` m/s north 10 m up, stop the setpoints, wait out COM_OF_LOSS_T."""
    rig.take_off(10.0)
    for _ in range(40):
        rig.setpoint(OFFBOARD_VEL, vel=(vx, 0.0, 0.0))
        rig.run(0.1)
        if rig.v.mode != fm.PX4_OFFBOARD:
            assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
    rig.run(rig.v.params["COM_OF_LOSS_T"] + 0.2)


def _manual_control(rig: Rig) -> None:
    """MANUAL_CONTROL with the sticks centred (throttle mid)."""
    rig.send(mavlink.MAVLink_manual_control_message(SYSID, 0, 0, 500, 0, 0))


def test_px4_offboard_loss_without_sticks_descends_level_in_posctl_and_lands() -> None:
    rig = Rig("px4")
    v = rig.v
    _offboard_loss_at_speed(rig, 2.0)
    hb = rig.heartbeat()
    assert hb.custom_mode == fm.PX4_POSCTL and hb.system_status == mavlink.MAV_STATE_CRITICAL
    rig.run(2.0)  # the descent settles
    land_speed, drag = v.params["MPC_LAND_SPEED"], v.params["SIM_DRAG"]
    assert abs(v.pm.vel[2] - land_speed) < 0.15
    assert v.cmd_acc[0] == 0.0 and v.cmd_acc[1] == 0.0  # no horizontal command
    assert v.telemetry.landed_state() == mavlink.MAV_LANDED_STATE_IN_AIR
    vx0 = v.pm.vel[0]
    assert vx0 > 0.0  # still drifting the way it flew
    rig.run(0.5)
    assert abs(v.pm.vel[0] / vx0 - math.exp(-drag * 0.5)) < 0.05  # slowed by drag alone
    assert abs(v.pm.vel[2] - land_speed) < 0.15
    for _ in range(300):
        rig.gcs_heartbeat()  # keeps the rig a peer that hears the disarm text
        rig.run(0.1)
        if not v.armed:
            break
    assert not v.armed and v.landed
    assert any("auto disarm on land" in t for t in rig.texts())


def test_px4_posctl_holds_after_offboard_loss_while_manual_control_streams() -> None:
    rig = Rig("px4")
    v = rig.v
    rig.take_off(10.0)
    for _ in range(5):
        rig.setpoint(OFFBOARD_VEL)
        _manual_control(rig)
        rig.run(0.1)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
    for _ in range(80):  # setpoints stop, the sticks keep coming: 8 s
        _manual_control(rig)
        rig.run(0.1)
    assert v.mode == fm.PX4_POSCTL and v.failsafes.offboard_failsafe
    assert abs(v.altitude - 10.0) < 0.3 and abs(v.pm.vel[2]) < 0.1


def test_px4_posctl_holds_again_when_manual_control_returns() -> None:
    rig = Rig("px4")
    v = rig.v
    _offboard_loss_at_speed(rig, 0.0)
    rig.run(2.0)
    assert v.mode == fm.PX4_POSCTL and v.pm.vel[2] > 0.5  # descending
    for _ in range(40):
        _manual_control(rig)
        rig.run(0.1)
    alt = v.altitude
    for _ in range(30):
        _manual_control(rig)
        rig.run(0.1)
    assert abs(v.altitude - alt) < 0.1 and abs(v.pm.vel[2]) < 0.1
    assert v.armed and not v.landed


def test_px4_posctl_is_refused_armed_without_manual_control_and_entered_with_it() -> None:
    rig = Rig("px4")
    rig.take_off()
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == \
        mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert rig.v.mode == fm.PX4_HOLD
    assert any("Position is currently not available" in t for t in rig.texts())
    _manual_control(rig)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.v.mode == fm.PX4_POSCTL


def test_px4_arming_in_posctl_needs_manual_control() -> None:
    rig = Rig("px4")
    rig.run(1.0)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == \
        mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("no manual control input" in t for t in rig.texts())
    _manual_control(rig)
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED


def test_motors_off_failsafe_goes_through_disarm() -> None:
    rig = Rig("px4")
    rig.take_off()
    rig.v.set_param("NAV_DLL_ACT", 6)  # Disarm
    rig.v.set_param("COM_DL_LOSS_T", 1)
    rig.gcs_heartbeat()
    rig.received()
    rig.run(1.5)
    texts = rig.texts()
    assert not rig.v.armed
    assert "Failsafe: motors off" in texts
    assert any(t.startswith("Disarmed: GCS failsafe") for t in texts), texts
    assert rig.v.target.kind == "none"


def test_guid_timeout_counts_simulated_time_when_steps_are_skipped() -> None:
    rig = Rig("ardupilot")
    rig.v.set_param("GUID_TIMEOUT", 1.0)
    rig.take_off()
    rig.setpoint(OFFBOARD_VEL, vel=(2.0, 0.0, 0.0))
    # 0.6 s of physics while the wall clock runs 3 s: the fleet skipped 4 steps in 5
    rig.run(0.6, wall_per_step=5 * rig.v.dt)
    assert rig.v.target.kind == "vel" and rig.v.target.vel[0] == 2.0
    assert not any("timeout" in t for t in rig.texts())
    rig.run(0.6, wall_per_step=5 * rig.v.dt)
    assert rig.v.target.vel[0] == 0.0
    assert any("timeout" in t for t in rig.texts())


def test_auto_disarm_delay_counts_simulated_time_when_steps_are_skipped() -> None:
    rig = Rig("ardupilot")
    rig.v.set_param("DISARM_DELAY", 2)
    rig.run(1.0)
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    rig.run(1.5, wall_per_step=4 * rig.v.dt)  # 6 s of wall clock, 1.5 s simulated
    assert rig.v.armed
    rig.run(1.0, wall_per_step=4 * rig.v.dt)
    assert not rig.v.armed
    assert any("auto disarm" in t for t in rig.texts())
