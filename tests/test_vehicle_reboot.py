"""``MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN`` as each autopilot answers it, and what a reboot
does to the simulated vehicle (boot clock, arming, mode, streams, what is kept)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import Rig

M = mavlink
REBOOT = M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN


@pytest.mark.parametrize(("flavour", "param1", "result"), [
    ("ardupilot", 1, M.MAV_RESULT_ACCEPTED), ("ardupilot", 3, M.MAV_RESULT_ACCEPTED),
    ("ardupilot", 0, M.MAV_RESULT_UNSUPPORTED), ("ardupilot", 2, M.MAV_RESULT_UNSUPPORTED),
    ("px4", 1, M.MAV_RESULT_ACCEPTED), ("px4", 3, M.MAV_RESULT_ACCEPTED),
    ("px4", 0, M.MAV_RESULT_ACCEPTED), ("px4", 2, M.MAV_RESULT_DENIED),
])
def test_disarmed_answers(flavour: str, param1: float, result: int) -> None:
    rig = Rig(flavour)
    rig.run(2.0)
    assert rig.command(REBOOT, param1) == result
    rig.run(1.0)
    restarts = param1 in (1, 3)
    assert rig.v.reboots == (1 if restarts else 0)
    assert (rig.v.time_boot_ms() < 1000) is restarts


@pytest.mark.parametrize(("flavour", "result"), [("ardupilot", M.MAV_RESULT_FAILED),
                                                 ("px4", M.MAV_RESULT_DENIED)])
def test_refused_while_armed(flavour: str, result: int) -> None:
    rig = Rig(flavour)
    rig.run(2.0)
    rig.take_off()
    for param1 in (0, 1) if flavour == "ardupilot" else (1,):
        assert rig.command(REBOOT, param1) == result
    rig.run(1.0)
    assert rig.v.reboots == 0 and rig.v.armed


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_the_ack_goes_out_before_the_restart(flavour: str) -> None:
    rig = Rig(flavour)
    rig.run(2.0)
    before = rig.v.time_boot_ms()
    assert rig.command(REBOOT, 1) == M.MAV_RESULT_ACCEPTED
    assert rig.v.reboots == 0 and rig.v.time_boot_ms() >= before
    rig.run(0.5)
    assert rig.v.reboots == 1


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_reboot_in_flight_leaves_it_disarmed_on_the_ground_in_its_boot_mode(
        flavour: str) -> None:
    rig = Rig(flavour)
    rig.run(2.0)
    v = rig.v
    v.set_param("SR0_POSITION" if flavour == "ardupilot" else "MIS_TAKEOFF_ALT", 3.0)
    rig.take_off()
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                       200_000) == M.MAV_RESULT_ACCEPTED
    position = v.position_ned
    boot_ms = v.time_boot_ms()
    v.reboot()
    rig.run(1.0)
    assert v.reboots == 1 and not v.armed and v.landed
    assert v.time_boot_ms() < boot_ms and v.time_boot_ms() <= 1000
    assert v.mode == v.flavour.initial_mode
    assert v.altitude == pytest.approx(0.0, abs=0.01)
    assert v.position_ned[:2] == pytest.approx(position[:2], abs=0.5)
    assert M.MAVLINK_MSG_ID_SYSTEM_TIME not in v.streams.overrides  # not stored
    assert v.params["SR0_POSITION" if flavour == "ardupilot" else "MIS_TAKEOFF_ALT"] == 3.0
    heartbeat = rig.heartbeat()
    assert not heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert heartbeat.custom_mode == v.flavour.initial_mode
