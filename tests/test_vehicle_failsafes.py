"""Failsafe and clock faults found in review (issue 9 item 6), on an in-process vehicle."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import Rig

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
