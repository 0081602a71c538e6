"""PX4 flavour over real UDP with raw pymavlink: default streams, OFFBOARD entry rules,
takeoff with MIS_TAKEOFF_ALT, raw acceleration setpoints, COM_OF_LOSS_T and NAV_DLL_ACT
failsafes, byte-wise integer parameters, arming refusals."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.testing import Client, VehiclePool, running_fleet

pytestmark = pytest.mark.protocol

N = 12
OFFBOARD = 6 << 16
POSCTL = 3 << 16
HOLD = (4 << 16) | (3 << 24)
TAKEOFF = (4 << 16) | (2 << 24)
LAND = (4 << 16) | (6 << 24)
RTL = (4 << 16) | (5 << 24)
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
INT32 = mavlink.MAV_PARAM_TYPE_INT32


@pytest.fixture(scope="module")
def pool() -> Iterator[VehiclePool]:
    with running_fleet(N, "px4", sysid_base=11) as fleet:
        yield VehiclePool(fleet)


@pytest.fixture
def px4(pool: VehiclePool) -> Iterator[tuple[Client, Vehicle]]:
    """A fresh PX4 vehicle of the module's fleet and a client connected to it."""
    with pool.client() as rig:
        yield rig


def stream(c: Client, seconds: float, afz: float = 0.0, hz: float = 20.0,
           **setpoint: object) -> None:
    """Stream setpoints for ``seconds`` (an acceleration one unless ``setpoint`` is given)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if setpoint:
            c.setpoint(**setpoint)  # type: ignore[arg-type]
        else:
            c.accel_setpoint(0.0, 0.0, afz)
        time.sleep(1.0 / hz)


def takeoff(c: Client, alt: float = 3.0) -> None:
    """MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF (param7 NaN, as MAVSDK sends) and wait for HOLD."""
    c.param_set("MPC_TKO_SPEED", 3.0)
    c.param_set("MIS_TAKEOFF_ALT", alt)
    assert c.arm() == ACCEPTED
    nan = float("nan")
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, nan) == ACCEPTED
    c.wait("HEARTBEAT", 15, lambda m: m.custom_mode == HOLD)
    c.wait("GLOBAL_POSITION_INT", 5, lambda m: abs(m.relative_alt / 1000 - alt) < 0.15
           and abs(m.vz) < 15)


def test_heartbeat_and_default_streams(px4: tuple[Client, Vehicle]) -> None:
    c, v = px4
    hb = c.wait("HEARTBEAT", 3)
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.get_srcSystem() == v.sysid and hb.get_srcComponent() == 1
    assert hb.custom_mode == HOLD and hb.system_status == mavlink.MAV_STATE_STANDBY
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # interval 0 = back to the flavour's default rate
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 0) == ACCEPTED
    c.drain()
    msgs = c.collect(2.0)
    counts: dict[str, int] = {}
    for m in msgs:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    # PX4's default set of the onboard link the SITL gives APIs: ATTITUDE 100 Hz,
    # GLOBAL_POSITION_INT 50 Hz, SYS_STATUS 5 Hz, ... (a loaded machine sends fewer)
    assert 60 <= counts.get("ATTITUDE", 0) <= 210, counts
    assert 30 <= counts.get("GLOBAL_POSITION_INT", 0) <= 105, counts
    for name in ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GPS_RAW_INT",
                 "LOCAL_POSITION_NED", "BATTERY_STATUS", "HOME_POSITION", "VFR_HUD"):
        assert counts.get(name, 0) >= 1, (name, counts)


def test_offboard_needs_a_live_setpoint_signal(px4: tuple[Client, Vehicle]) -> None:
    c, _v = px4
    # disarmed, PX4 enters any mode (UserModeIntention); arming then needs the signal
    assert c.set_mode_px4(6) == ACCEPTED
    assert c.wait("HEARTBEAT", 3).custom_mode == OFFBOARD
    assert c.arm() == REJECTED
    c.wait("STATUSTEXT", 3, lambda m: "no offboard signal" in m.text)
    assert c.set_mode_px4(4, 3) == ACCEPTED
    assert c.arm() == ACCEPTED  # armed in HOLD: now OFFBOARD needs a live signal
    assert c.set_mode_px4(6) == REJECTED
    c.wait("STATUSTEXT", 3, lambda m: "Offboard" in m.text)
    c.accel_setpoint(0.0, 0.0, 0.0)  # one setpoint is a signal for COM_OF_LOSS_T (1 s)
    c.wait("HEARTBEAT", 3)
    time.sleep(1.5)  # ...and then it is lost
    assert c.set_mode_px4(6) == REJECTED
    c.accel_setpoint(0.0, 0.0, 0.0)
    assert c.set_mode_px4(6) == ACCEPTED
    assert c.wait("HEARTBEAT", 3).custom_mode == OFFBOARD


def test_offboard_then_arm_climbs_with_setpoints(px4: tuple[Client, Vehicle]) -> None:
    c, v = px4
    sp = {"type_mask": 0xDF8, "pos": (0.0, 0.0, -3.0)}
    stream(c, 1.2, **sp)
    assert c.set_mode_px4(6) == ACCEPTED
    assert c.arm() == ACCEPTED
    # spool-up (COM_SPOOLUP_TIME 1 s), the take-off ramp (MPC_TKO_RAMP_T 3 s), the climb
    stream(c, 8.0, **sp)
    assert abs(v.altitude - 3.0) < 0.3 and not v.landed
    assert c.wait("HEARTBEAT", 3).custom_mode == OFFBOARD


def test_takeoff_uses_mis_takeoff_alt_then_raw_acceleration(px4: tuple[Client, Vehicle]) -> None:
    c, v = px4
    takeoff(c, 3.5)
    assert abs(v.altitude - 3.5) < 0.15
    stream(c, 1.1)
    assert c.set_mode_px4(6) == ACCEPTED
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        c.accel_setpoint(0.0, 2.0, 0.0)
        time.sleep(0.05)
    # open loop, as PX4 SIH: the east velocity rises toward a / SIM_DRAG (2 m/s) behind the
    # setpoint's lag, well under a*t (3 m/s); vertical acceleration 0 keeps the altitude
    assert 0.3 < v.velocity_ned[1] < 2.0, v.velocity_ned
    assert abs(v.altitude - 3.5) < 0.3


def test_offboard_loss_falls_back_to_com_obl_rc_act(px4: tuple[Client, Vehicle]) -> None:
    c, _v = px4
    c.param_set("COM_OF_LOSS_T", 0.3)
    takeoff(c)
    stream(c, 1.1)
    assert c.set_mode_px4(6) == ACCEPTED
    stream(c, 0.3)
    t0 = time.monotonic()
    hb = c.wait("HEARTBEAT", 4, lambda m: m.custom_mode != OFFBOARD)
    assert time.monotonic() - t0 < 2.5
    assert hb.custom_mode == POSCTL  # COM_OBL_RC_ACT 0 (Position), as PX4 1.16 SIH
    c.wait("STATUSTEXT", 3, lambda m: "offboard" in m.text.lower())
    # no MANUAL_CONTROL: POSCTL descends at MPC_LAND_SPEED (0.7 m/s), as PX4 1.16 SIH
    c.wait("LOCAL_POSITION_NED", 4, lambda m: abs(m.vz - 0.7) < 0.15)
    # action 4 = Land
    pv = c.param_set("COM_OBL_RC_ACT", 4, INT32, bytewise=True)
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    stream(c, 1.1)
    assert c.set_mode_px4(6) == ACCEPTED
    c.wait("HEARTBEAT", 4, lambda m: m.custom_mode == LAND)


def test_bytewise_int_params_and_sysid(px4: tuple[Client, Vehicle]) -> None:
    c, v = px4
    pv = c.param_get("MAV_SYS_ID")
    assert pv.param_type == INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == v.sysid
    pv = c.param_get("MIS_TAKEOFF_ALT")
    assert pv.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and math.isclose(pv.param_value, 2.5)
    pv = c.param_set("NAV_DLL_ACT", 2, INT32, bytewise=True)
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 2
    assert v.params["NAV_DLL_ACT"] == 2.0


def test_gcs_link_loss_nav_dll_act(px4: tuple[Client, Vehicle]) -> None:
    c, _v = px4
    takeoff(c)
    c.heartbeat()
    c.param_set("COM_DL_LOSS_T", 1, INT32, bytewise=True)
    c.param_set("NAV_DLL_ACT", 2, INT32, bytewise=True)
    t0 = time.monotonic()
    hb = c.wait("HEARTBEAT", 5, lambda m: m.custom_mode == RTL)
    assert 0.8 < time.monotonic() - t0 < 3.0
    assert hb.system_status == mavlink.MAV_STATE_CRITICAL


def test_arming_refusals_and_disarm_in_flight(px4: tuple[Client, Vehicle]) -> None:
    c, v = px4
    assert c.set_mode_px4(4, 6) == ACCEPTED  # AUTO_LAND
    assert c.arm() == REJECTED
    c.wait("STATUSTEXT", 3, lambda m: "Arming denied" in m.text)
    assert c.set_mode_px4(4, 3) == ACCEPTED
    # a main mode PX4 does not have changes nothing and is ACCEPTED (commander)
    assert c.set_mode_px4(9) == ACCEPTED
    assert c.wait("HEARTBEAT", 3).custom_mode == HOLD
    takeoff(c, 2.0)
    assert c.disarm() == REJECTED
    c.wait("STATUSTEXT", 3, lambda m: "not landed" in m.text)
    assert v.armed
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    c.wait("HEARTBEAT", 10, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert v.landed  # auto-disarmed after COM_DISARM_LAND


def test_body_frame_velocity_and_unsupported_frame(px4: tuple[Client, Vehicle]) -> None:
    c, v = px4
    takeoff(c)
    # a LOCAL_OFFSET_NED setpoint is not accepted by PX4: no offboard signal
    stream(c, 1.2, type_mask=0xDC7, vel=(1.0, 0, 0), frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED)
    assert c.set_mode_px4(6) == REJECTED
    # yaw the vehicle to 90 deg (east) with a position+yaw setpoint in OFFBOARD
    here = v.position_ned
    sp = {"type_mask": 0x9F8, "pos": here, "yaw": math.pi / 2}
    stream(c, 1.1, **sp)
    assert c.set_mode_px4(6) == ACCEPTED
    stream(c, 2.0, **sp)
    assert abs(v.pm.yaw - math.pi / 2) < 0.1
    # body-frame forward velocity now means east
    stream(c, 2.0, type_mask=0xDC7, vel=(2.0, 0.0, 0.0), frame=mavlink.MAV_FRAME_BODY_NED)
    vn, ve, _ = v.velocity_ned
    assert ve > 1.5 and abs(vn) < 0.4


def test_preflight_auto_disarm(px4: tuple[Client, Vehicle]) -> None:
    c, _v = px4
    c.param_set("COM_DISARM_PRFLT", 1.0)
    assert c.arm() == ACCEPTED
    t0 = time.monotonic()
    c.wait("HEARTBEAT", 4, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert 0.8 < time.monotonic() - t0 < 3.0
