"""Boot-time stream rates (vehicle-sim --stream) under the flavour defaults and
SET_MESSAGE_INTERVAL, on an in-process vehicle with a fake clock."""

from __future__ import annotations

from collections import Counter

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import Rig

from vehicle_sim import Fleet, FleetConfig
from vehicle_sim.vehicle import PX4_DEFAULT_RATES
from vehicle_sim.vehicle.streams import PX4_NORMAL_RATES, PX4_ONBOARD_RATES

M = mavlink
SECONDS = 4.0


def _counts(rig: Rig) -> Counter[str]:
    """Messages of each type the vehicle streams to a ground station in SECONDS."""
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    rig.received()
    rig.run(SECONDS)
    return Counter(m.get_type() for m in rig.received())


def test_boot_rate_replaces_the_px4_default_and_zero_turns_a_stream_off():
    rig = Rig("px4")
    rig.v.set_stream_rate("RC_CHANNELS", 0)
    rig.v.set_stream_rate("ATTITUDE", 2.0)
    counts = _counts(rig)
    assert counts["RC_CHANNELS"] == 0
    assert abs(counts["ATTITUDE"] - 2.0 * SECONDS) <= 1
    gpi = PX4_DEFAULT_RATES[M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
    assert abs(counts["GLOBAL_POSITION_INT"] - gpi * SECONDS) <= 1


def test_px4_streams_the_onboard_set_by_default_and_the_normal_set_in_mav_0_mode_0():
    onboard = _counts(Rig("px4"))
    for mid, hz in PX4_ONBOARD_RATES.items():
        name = M.mavlink_map[mid].msgname
        assert abs(onboard[name] - hz * SECONDS) <= max(1, 0.05 * hz * SECONDS), name
    assert onboard["RC_CHANNELS"] == 0  # the SITL's onboard link has no RC to report
    rig = Rig("px4")
    rig.v.set_param("MAV_0_MODE", 0)
    normal = _counts(rig)
    for mid, hz in PX4_NORMAL_RATES.items():
        name = M.mavlink_map[mid].msgname
        assert abs(normal[name] - hz * SECONDS) <= max(1, 0.05 * hz * SECONDS), name
    assert normal["ATTITUDE_QUATERNION"] == 0


def test_boot_rate_streams_an_ardupilot_message_no_group_asked_for():
    rig = Rig("ardupilot")
    rig.v.set_stream_rate("EXTENDED_SYS_STATE", 5.0)
    counts = _counts(rig)
    assert abs(counts["EXTENDED_SYS_STATE"] - 5.0 * SECONDS) <= 1
    assert counts["ATTITUDE"] == 0


def test_set_message_interval_overrides_and_its_default_returns_to_the_boot_rate():
    rig = Rig("px4")
    rig.v.set_stream_rate("ATTITUDE", 2.0)
    mid = M.MAVLINK_MSG_ID_ATTITUDE
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e5) == M.MAV_RESULT_ACCEPTED
    assert abs(_counts(rig)["ATTITUDE"] - 10.0 * SECONDS) <= 1
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0) == M.MAV_RESULT_ACCEPTED
    assert abs(_counts(rig)["ATTITUDE"] - 2.0 * SECONDS) <= 1


@pytest.mark.parametrize(("name", "rate", "message"), [
    ("NO_SUCH", 1.0, "not a message the px4 vehicle streams"),
    ("AUTOPILOT_VERSION", 1.0, "not a message the px4 vehicle streams"),
    ("EKF_STATUS_REPORT", 1.0, "not a message the px4 vehicle streams"),
    ("ATTITUDE", float("nan"), "rate must be 0..1000 Hz"),
    ("ATTITUDE", 1e4, "rate must be 0..1000 Hz"),
])
def test_bad_stream_rates_are_refused(name, rate, message):
    with pytest.raises(ValueError, match=message):
        Rig("px4").v.set_stream_rate(name, rate)


def test_fleet_sets_the_boot_rates_on_every_vehicle():
    fleet = Fleet(FleetConfig(count=3, flavour="px4", streams={"VFR_HUD": 0.0}))
    assert all(v.streams.interval(M.MAVLINK_MSG_ID_VFR_HUD) == 0.0 for v in fleet.vehicles)
    with pytest.raises(ValueError, match="stream BOGUS"):
        Fleet(FleetConfig(count=1, streams={"BOGUS": 1.0}))


@pytest.mark.parametrize(("flavour", "mode", "pushed"), [
    ("ardupilot", 2, True),  # ALT_HOLD: Copter::set_mode sends MSG_HEARTBEAT at once
    ("px4", 2 << 16, False),  # ALTCTL: the HEARTBEAT keeps its 1 Hz schedule
])
def test_only_ardupilot_sends_a_heartbeat_right_after_a_mode_change(flavour, mode, pushed):
    rig = Rig(flavour)
    rig.gcs_heartbeat()
    rig.run(1.5)  # past the first scheduled HEARTBEAT
    rig.received()
    main, sub = (mode, 0) if flavour == "ardupilot" else (mode >> 16, 0)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main,
                       sub) == M.MAV_RESULT_ACCEPTED
    rig.run(rig.v.dt)
    beats = [m for m in rig.received() if m.get_type() == "HEARTBEAT"]
    assert [b.custom_mode for b in beats] == ([mode] if pushed else [])
    rig.run(1.0)  # the schedule goes on as before: one HEARTBEAT a second
    beats = [m for m in rig.received() if m.get_type() == "HEARTBEAT"]
    assert [b.custom_mode for b in beats] == [mode]
