"""ArduPilot-Copter flavour over real UDP with raw pymavlink: modes, arming, takeoff,
setpoints (every accepted type_mask/frame, GUID_OPTIONS raw vs integrated acceleration),
GUID_TIMEOUT, LAND/RTL/BRAKE/LOITER, GCS failsafe."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.testing import Client, VehiclePool, running_fleet

pytestmark = pytest.mark.protocol

N = 20
GUIDED, LOITER, RTL, LAND, BRAKE, STABILIZE = 4, 5, 6, 9, 17, 0
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
FAILED = mavlink.MAV_RESULT_FAILED


@pytest.fixture(scope="module")
def pool() -> Iterator[VehiclePool]:
    with running_fleet(N, "ardupilot") as fleet:
        yield VehiclePool(fleet)


@pytest.fixture
def ap(pool: VehiclePool) -> Iterator[tuple[Client, Vehicle]]:
    """A fresh vehicle of the module's fleet and a client connected to it."""
    with pool.client() as rig:
        yield rig


def fly(c: Client, alt: float = 3.0) -> None:
    """GUIDED, arm, NAV_TAKEOFF to ``alt`` and wait until it hovers there."""
    c.param_set("WPNAV_SPEED_UP", 800.0)
    assert c.set_mode_ardupilot(GUIDED) == ACCEPTED
    assert c.arm() == ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == ACCEPTED
    c.wait("GLOBAL_POSITION_INT", 15,
           lambda m: abs(m.relative_alt / 1000.0 - alt) < 0.1 and abs(m.vz) < 15)


def test_heartbeat_identity_and_flags(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    hb = c.wait("HEARTBEAT", 3)
    assert hb.get_srcSystem() == v.sysid and hb.get_srcComponent() == 1
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == STABILIZE and hb.system_status == mavlink.MAV_STATE_STANDBY
    assert c.set_mode_ardupilot(GUIDED) == ACCEPTED
    assert c.arm() == ACCEPTED
    hb = c.wait("HEARTBEAT", 3, lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == GUIDED
    ess = c.wait("EXTENDED_SYS_STATE", 3) if c.set_interval(245, 5) == ACCEPTED else None
    assert ess is not None and ess.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert c.disarm() == ACCEPTED
    c.wait("HEARTBEAT", 3, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def test_guided_takeoff_and_telemetry_frames(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    c.set_interval(32, 10)
    c.set_interval(245, 5)
    fly(c, 5.0)
    assert c.wait("HEARTBEAT", 3).system_status == mavlink.MAV_STATE_ACTIVE
    gpi = c.wait("GLOBAL_POSITION_INT", 3)
    assert abs(gpi.alt / 1000.0 - (v.home.alt + 5.0)) < 0.3  # AMSL mm
    assert abs(gpi.lat / 1e7 - v.home.lat) < 1e-6
    lpn = c.wait("LOCAL_POSITION_NED", 3)
    assert abs(lpn.z + 5.0) < 0.3  # NED: up is negative z
    ess = c.wait("EXTENDED_SYS_STATE", 3)
    assert ess.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR


def test_takeoff_refused_unless_guided_and_armed(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    assert c.set_mode_ardupilot(GUIDED) == ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == FAILED  # no text
    assert c.set_mode_ardupilot(LOITER) == ACCEPTED
    assert c.arm() == ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == FAILED
    assert v.landed and v.altitude == 0.0
    # arming is refused in a mode that cannot be armed in, with a reason
    assert c.disarm() == ACCEPTED
    assert c.set_mode_ardupilot(LAND) == ACCEPTED
    assert c.arm() == FAILED
    c.wait("STATUSTEXT", 3, lambda m: "LAND mode not armable" in m.text)
    assert c.arm(force=True) == ACCEPTED


def test_setpoints_do_nothing_on_the_ground(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    assert c.set_mode_ardupilot(GUIDED) == ACCEPTED
    assert c.arm() == ACCEPTED
    for _ in range(20):
        c.accel_setpoint(2.0, 0.0, -3.0)
        time.sleep(0.05)
    assert v.landed and v.position_ned == (0.0, 0.0, 0.0)
    assert v.stats.setpoints_ignored >= 20


def test_acceleration_setpoint_raw_with_guid_options(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    pv = c.param_set("GUID_OPTIONS", 48, mavlink.MAV_PARAM_TYPE_INT32)
    assert pv.param_value == 48.0 and pv.param_type == mavlink.MAV_PARAM_TYPE_INT32
    fly(c)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        c.accel_setpoint(2.0, 0.0, 0.0)
        time.sleep(0.05)
    vn = v.velocity_ned[0]
    # raw 2 m/s^2 for 1.5 s behind the lag fitted to ArduCopter SITL (SIM_ACC_TC +
    # SIM_AIN_TC) and drag: 1-2 m/s north, under the ideal 3 m/s
    assert 0.8 < vn < 3.0, vn
    assert abs(v.altitude - 3.0) < 0.3  # vertical stays stabilised
    assert v.stats.setpoints_accepted >= 25


def test_acceleration_setpoint_integrated_without_guid_options(
        ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    fly(c)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        c.accel_setpoint(0.0, 2.0, 0.0)
        time.sleep(0.05)
    target = v.target
    assert target.kind == "accel" and target.pos is not None
    # the integrated targets: velocity ~ a t, position ~ a t^2 / 2 ahead of the start
    assert 2.4 < target.vel[1] < 3.6
    assert 1.5 < target.pos[1] < 3.5
    assert v.velocity_ned[1] > 1.5
    # after stopping, Copter's loops hold the last integrated targets (no drift to zero)
    c.accel_setpoint(0.0, 0.0, 0.0)
    time.sleep(0.5)
    assert abs(v.velocity_ned[1] - v.target.vel[1]) < 1.0


def test_guid_timeout_zeroes_targets_and_stays_guided(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    c.param_set("GUID_TIMEOUT", 0.5)
    c.param_set("GUID_OPTIONS", 48, mavlink.MAV_PARAM_TYPE_INT32)
    fly(c)
    for _ in range(10):
        c.setpoint(0xDC7, vel=(3.0, 0.0, 0.0))  # velocity only
        time.sleep(0.05)
    time.sleep(0.2)
    assert v.velocity_ned[0] > 1.5
    sent = time.monotonic()
    c.wait("STATUSTEXT", 3, lambda m: "timeout" in m.text)
    assert time.monotonic() - sent < 1.5
    time.sleep(2.0)
    assert abs(v.velocity_ned[0]) < 0.3
    assert c.wait("HEARTBEAT", 3).custom_mode == GUIDED


def test_position_setpoint_frames(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    fly(c)

    def settle(n: float, e: float) -> None:
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline and math.hypot(v.position_ned[0] - n,
                                                         v.position_ned[1] - e) > 0.15:
            time.sleep(0.05)
        assert math.hypot(v.position_ned[0] - n, v.position_ned[1] - e) <= 0.15
        assert abs(v.altitude - 3.0) < 0.3

    c.setpoint(0xDF8, pos=(1.5, 0.0, -3.0), frame=mavlink.MAV_FRAME_LOCAL_NED)
    settle(1.5, 0.0)
    # offsets from the current position
    c.setpoint(0xDF8, pos=(0.0, 1.5, 0.0), frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED)
    settle(1.5, 1.5)
    # body frame: rotated by the vehicle's yaw (0 here), relative to it
    assert abs(v.pm.yaw) < 0.01
    c.setpoint(0xDF8, pos=(-1.5, 0.0, 0.0), frame=mavlink.MAV_FRAME_BODY_OFFSET_NED)
    settle(0.0, 1.5)


def test_posvel_and_global_setpoints_and_bad_input(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    fly(c)
    # unsupported frame: Copter stops (holds) and the message does nothing else
    c.setpoint(0xDC7, vel=(3.0, 0, 0), frame=mavlink.MAV_FRAME_GLOBAL)
    time.sleep(0.3)
    assert abs(v.velocity_ned[0]) < 0.2
    # SET_POSITION_TARGET_GLOBAL_INT to a point 3 m east, relative altitude 6 m
    lat = v.home.lat
    lon = v.home.lon + math.degrees(3.0 / (6378137.0 * math.cos(math.radians(lat))))
    c.mav.set_position_target_global_int_send(
        0, v.sysid, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0xDF8, round(lat * 1e7),
        round(lon * 1e7), 6.0, 0, 0, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and abs(v.position_ned[1] - 3.0) > 0.15:
        time.sleep(0.1)
    assert abs(v.position_ned[1] - 3.0) < 0.15 and abs(v.altitude - 6.0) < 0.3
    # NaN and huge values are refused with a STATUSTEXT and counted
    before = v.stats.setpoints_rejected
    c.accel_setpoint(float("nan"), 0.0, 0.0)
    c.wait("STATUSTEXT", 3, lambda m: "refused" in m.text)
    c.accel_setpoint(1e30, 0.0, 0.0)
    time.sleep(0.3)
    assert v.stats.setpoints_rejected == before + 2
    assert all(math.isfinite(x) for x in v.position_ned)


def test_disarm_refused_in_flight_land_and_auto_disarm(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    c.param_set("LAND_SPEED", 150, mavlink.MAV_PARAM_TYPE_INT16)
    fly(c, 3.0)
    assert c.disarm() == FAILED
    assert v.armed
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    assert c.wait("HEARTBEAT", 3).custom_mode == LAND
    c.wait("HEARTBEAT", 15, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert v.landed and abs(v.altitude) < 0.05


def test_rtl_returns_home_and_lands(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    c.param_set("RTL_ALT", 500, mavlink.MAV_PARAM_TYPE_INT16)
    c.param_set("LAND_SPEED", 250, mavlink.MAV_PARAM_TYPE_INT16)
    fly(c)
    c.setpoint(0xDF8, pos=(4.0, 0.0, -3.0))
    time.sleep(2.5)
    assert v.position_ned[0] > 3.0
    assert c.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED
    c.wait_alt(5.0, timeout=10, tol=0.4)  # climbs to RTL_ALT first
    c.wait("HEARTBEAT", 25, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    n, e, _ = v.position_ned
    assert math.hypot(n, e) < 0.6 and v.landed


def test_brake_and_loiter_hold_position(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    fly(c)
    for _ in range(10):
        c.setpoint(0xDC7, vel=(4.0, 0.0, 0.0))
        time.sleep(0.1)
    assert c.set_mode_ardupilot(BRAKE) == ACCEPTED
    time.sleep(2.0)
    p1 = v.position_ned
    assert abs(v.velocity_ned[0]) < 0.3
    assert c.set_mode_ardupilot(LOITER) == ACCEPTED
    for _ in range(5):
        c.setpoint(0xDC7, vel=(4.0, 0.0, 0.0))  # ignored outside GUIDED
        time.sleep(0.1)
    time.sleep(0.5)
    assert math.dist(p1, v.position_ned) < 0.5
    assert c.wait("HEARTBEAT", 3).custom_mode == LOITER


def test_gcs_failsafe_rtl_after_heartbeat_loss(ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    fly(c)
    c.heartbeat()
    c.param_set("FS_GCS_TIMEOUT", 1.0)
    c.param_set("FS_GCS_ENABLE", 1, mavlink.MAV_PARAM_TYPE_INT8)
    t0 = time.monotonic()
    hb = c.wait("HEARTBEAT", 5, lambda m: m.custom_mode == RTL)
    assert 0.8 < time.monotonic() - t0 < 3.0
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert v.gcs_failsafe
    c.heartbeat()
    c.wait("STATUSTEXT", 3, lambda m: "Cleared" in m.text)
    assert v.mode == RTL  # the failsafe action is not undone


def test_gcs_failsafe_ignores_other_sysids_and_is_off_by_default(
        ap: tuple[Client, Vehicle]) -> None:
    c, v = ap
    assert c.param_get("FS_GCS_ENABLE").param_value == 0.0
    fly(c)
    time.sleep(1.5)
    assert v.mode == GUIDED and not v.gcs_failsafe
