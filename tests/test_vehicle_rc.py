"""A pilot's sticks: RC_CHANNELS_OVERRIDE (ArduPilot mode switch) and MANUAL_CONTROL (PX4
stick override), in process."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import SYSID, Rig

from vehicle_sim import modes as fm
from vehicle_sim.vehicle.rc import mode_switch_position

KEEP = 65535  # RC_CHANNELS_OVERRIDE: leave the channel alone


def override(rig: Rig, **channels: int) -> None:
    values = [channels.get(f"ch{k}", KEEP) for k in range(1, 19)]
    rig.send(mavlink.MAVLink_rc_channels_override_message(SYSID, 1, *values))


def manual_control(rig: Rig, x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> None:
    rig.send(mavlink.MAVLink_manual_control_message(SYSID, x, y, z, r, 0))


def test_mode_switch_bands() -> None:
    assert [mode_switch_position(p) for p in (1000, 1231, 1361, 1491, 1621, 1750, 2000)] == \
        [1, 2, 3, 4, 5, 6, 6]


def test_ardupilot_mode_channel_switches_modes_as_a_transmitter() -> None:
    rig = Rig("ardupilot")
    for k, mode in enumerate((fm.AP_STABILIZE, fm.AP_LOITER, fm.AP_GUIDED, fm.AP_AUTO, fm.AP_RTL,
                              fm.AP_LAND), start=1):
        rig.v.set_param(f"FLTMODE{k}", mode)
    rig.take_off()
    override(rig, ch5=1300)  # position 2
    rig.run(0.1)
    assert rig.v.mode == fm.AP_LOITER
    override(rig, ch5=1310)  # same position: a GCS mode change is not undone
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, fm.AP_GUIDED) == 0
    override(rig, ch5=1320)
    assert rig.v.mode == fm.AP_GUIDED
    rig.received()
    override(rig, ch5=1550)  # position 4: AUTO; airborne, Copter 4.7 enters it (no mission: loiter)
    assert rig.v.mode == fm.AP_AUTO
    override(rig, ch5=1800)
    assert rig.v.mode == fm.AP_LAND
    assert rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 65) == 0
    rc = [m for m in rig.received() if m.get_type() == "RC_CHANNELS"][-1]
    assert rc.chan5_raw == 1800 and rc.chan1_raw == 1500
    rig.run(3.5)  # RC_OVERRIDE_TIME: the override lapses
    rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 65)
    rc = [m for m in rig.received() if m.get_type() == "RC_CHANNELS"][-1]
    assert rc.chan5_raw == 1000


def test_ardupilot_ignores_the_mode_channel_when_disabled_or_not_from_its_gcs() -> None:
    rig = Rig("ardupilot")
    rig.v.set_param("FLTMODE6", fm.AP_LOITER)
    rig.v.set_param("SYSID_MYGCS", 200)  # the override comes from 255
    override(rig, ch5=1900)
    assert rig.v.mode == fm.AP_STABILIZE
    rig.v.set_param("SYSID_MYGCS", 255)
    rig.v.set_param("FLTMODE_CH", 0)
    override(rig, ch5=1900)
    assert rig.v.mode == fm.AP_STABILIZE


def test_px4_sticks_take_over_offboard_only_when_com_rc_override_says_so() -> None:
    rig = Rig("px4")
    rig.take_off()
    for _ in range(5):
        rig.setpoint(0xDC7)
        rig.run(0.1)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
    manual_control(rig, x=800)
    rig.setpoint(0xDC7)
    assert rig.v.mode == fm.PX4_OFFBOARD  # COM_RC_OVERRIDE 1: auto modes only
    rig.v.set_param("COM_RC_OVERRIDE", 3)
    manual_control(rig, x=100)  # 10 %: below COM_RC_STICK_OV
    assert rig.v.mode == fm.PX4_OFFBOARD
    rig.received()
    manual_control(rig, x=800)
    assert rig.v.mode == fm.PX4_POSCTL
    assert any("took over" in t for t in rig.texts())


def test_px4_sticks_take_over_hold() -> None:
    rig = Rig("px4")
    rig.take_off()
    assert rig.v.mode == fm.PX4_HOLD
    manual_control(rig, r=-700)
    assert rig.v.mode == fm.PX4_POSCTL
