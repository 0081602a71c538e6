"""Repeated COMMAND_LONGs (a lossy link's duplicates and a sender's retries) are answered
as the firmware answers them: no de-duplication, and the same state again is ACCEPTED;
ArduPilot refuses a second take-off once the first has lifted the vehicle off."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import Rig

M = mavlink
ACCEPTED = M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize(("flavour", "mode"), [("ardupilot", (1, 4)), ("px4", (1, 4, 3))])
def test_a_repeated_mode_or_arm_is_accepted_again_and_changes_nothing(
        flavour: str, mode: tuple[float, ...]) -> None:
    rig = Rig(flavour)
    rig.run(2.0)
    for _ in range(2):
        assert rig.command(M.MAV_CMD_DO_SET_MODE, *mode) == ACCEPTED
    entered = rig.v.flight_mode
    for _ in range(2):
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert rig.v.armed and rig.v.flight_mode is entered
    assert rig.texts().count(rig.v.flavour.armed_text) == 1  # armed once


def test_ardupilot_a_repeated_takeoff_is_refused_and_the_first_flies_on() -> None:
    rig = Rig("ardupilot")
    rig.run(2.0)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == ACCEPTED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    takeoff = (0, 0, 0, 0, 0, 0, 5.0)
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, *takeoff) == ACCEPTED
    rig.run(1.0)
    assert rig.command(M.MAV_CMD_NAV_TAKEOFF, *takeoff) == M.MAV_RESULT_FAILED
    assert not [t for t in rig.texts() if "Takeoff" in t]  # no STATUSTEXT, as ArduCopter 4.7
    rig.run(6.0)
    assert rig.v.altitude == pytest.approx(5.0, abs=0.3)  # the first take-off flew on
