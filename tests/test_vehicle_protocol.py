"""The protocol both flavours share, over real UDP with raw pymavlink: default stream
rates, SET/GET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, REQUEST_MESSAGE, COMMAND_INT,
unknown commands, the parameter and mission protocols, TIMESYNC, battery, landed state,
POSITION_TARGET_LOCAL_NED, MAVLink 1, other sysids, bad input."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS
from vehicle_sim.testing import Client, VehiclePool, running_fleet

pytestmark = pytest.mark.protocol

N = 16
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
AP_GUIDED = 4
PX4_HOLD = (4 << 16) | (3 << 24)
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass
class Rig:
    """A client talking to one fresh vehicle of the module's fleet."""

    c: Client
    v: Vehicle
    flavour: str

    @property
    def px4(self) -> bool:
        return self.flavour == "px4"


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def pool(request: pytest.FixtureRequest) -> Iterator[VehiclePool]:
    with running_fleet(N, request.param, 40 if request.param == "ardupilot" else 60) as fleet:
        yield VehiclePool(fleet)


@pytest.fixture
def rig(pool: VehiclePool) -> Iterator[Rig]:
    with pool.client(position_hz=None) as (client, vehicle):
        yield Rig(client, vehicle, pool.fleet.config.flavour)


def counts(c: Client, seconds: float) -> Counter[str]:
    """Message counts by type over ``seconds`` of fresh traffic."""
    c.drain()
    return Counter(m.get_type() for m in c.collect(seconds))


def fly(r: Rig, alt: float = 3.0) -> None:
    """Take off to ``alt`` m above home the flavour's way and wait until it is there."""
    c = r.c
    if r.px4:
        c.param_set("MPC_TKO_SPEED", 3.0)
        c.param_set("MIS_TAKEOFF_ALT", alt)
        assert c.arm() == ACCEPTED
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == ACCEPTED
    else:
        c.param_set("WPNAV_SPEED_UP", 800.0)
        assert c.set_mode_ardupilot(AP_GUIDED) == ACCEPTED
        assert c.arm() == ACCEPTED
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == ACCEPTED
    deadline = time.monotonic() + 20
    while abs(r.v.altitude - alt) > 0.15 or abs(r.v.velocity_ned[2]) > 0.2:
        assert time.monotonic() < deadline, r.v.snapshot()
        time.sleep(0.1)


def interval_us(c: Client, msg_id: int) -> int:
    """MAV_CMD_GET_MESSAGE_INTERVAL: the MESSAGE_INTERVAL reply's interval_us."""
    assert c.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id) == ACCEPTED
    return int(c.wait("MESSAGE_INTERVAL", 3, lambda m: m.message_id == msg_id).interval_us)


# ---------------------------------------------------------------------------- streams
def test_default_stream_rates(rig: Rig) -> None:
    n = counts(rig.c, 2.0)
    assert 1 <= n["HEARTBEAT"] <= 3, n
    if rig.px4:
        # PX4's onboard-mode set (MAV_0_MODE 2, the API link): ATTITUDE 100 Hz,
        # GLOBAL_POSITION_INT 50 Hz, ...
        assert 160 <= n["ATTITUDE"] <= 220, n
        assert 80 <= n["GLOBAL_POSITION_INT"] <= 110, n
        assert n["SYS_STATUS"] >= 1 and n["EXTENDED_SYS_STATE"] >= 1, n
    else:
        # Copter's SR0_* are 0: nothing but HEARTBEAT until a GCS asks
        assert set(n) == {"HEARTBEAT"}, n


def test_set_message_interval_disable_and_default(rig: Rig) -> None:
    c = rig.c
    assert c.set_interval(33, 20) == ACCEPTED
    assert interval_us(c, 33) == 50_000
    n = counts(c, 1.0)
    assert 15 <= n["GLOBAL_POSITION_INT"] <= 25, n
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1) == ACCEPTED  # -1 = off
    assert interval_us(c, 33) == -1
    time.sleep(0.2)
    assert counts(c, 1.0)["GLOBAL_POSITION_INT"] == 0
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 0) == ACCEPTED  # 0 = default
    assert interval_us(c, 33) == (20_000 if rig.px4 else -1)
    # ArduPilot changes HEARTBEAT's rate like any other, PX4 refuses (FAILED); a message
    # it cannot send is refused: DENIED by ArduPilot, FAILED by PX4
    if rig.px4:
        assert c.set_interval(0, 5) == FAILED
    else:
        assert c.set_interval(0, 5) == ACCEPTED
        assert 4 <= counts(c, 1.0)["HEARTBEAT"] <= 6
        assert c.set_interval(0, 1) == ACCEPTED
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5) == (
        FAILED if rig.px4 else mavlink.MAV_RESULT_DENIED)
    assert c.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 9999) != ACCEPTED


def test_request_data_stream(rig: Rig) -> None:
    c = rig.c
    c.mav.request_data_stream_send(rig.v.sysid, 1, mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
    time.sleep(0.2)
    n = counts(c, 1.0)
    if rig.px4:
        # PX4 does not implement REQUEST_DATA_STREAM: its defaults (50 Hz) stay
        assert 40 <= n["GLOBAL_POSITION_INT"] <= 55, n
        return
    assert 8 <= n["GLOBAL_POSITION_INT"] <= 12 and n["LOCAL_POSITION_NED"] >= 8, n
    assert c.param_get("SR0_POSITION").param_value == 10
    c.mav.request_data_stream_send(rig.v.sysid, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1)
    time.sleep(0.2)
    n = counts(c, 1.0)
    for name in ("SYS_STATUS", "ATTITUDE", "VFR_HUD", "BATTERY_STATUS", "GPS_RAW_INT",
                 "GLOBAL_POSITION_INT"):
        assert 3 <= n[name] <= 5, (name, n)
    # Copter streams these only when asked for with SET_MESSAGE_INTERVAL
    assert "EXTENDED_SYS_STATE" not in n and "POSITION_TARGET_LOCAL_NED" not in n, n
    c.mav.request_data_stream_send(rig.v.sysid, 1, mavlink.MAV_DATA_STREAM_ALL, 0, 0)
    time.sleep(0.2)
    assert set(counts(c, 1.2)) <= {"HEARTBEAT"}


def test_request_message_autopilot_version_and_home(rig: Rig) -> None:
    c, v = rig.c, rig.v
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED
    av = c.wait("AUTOPILOT_VERSION", 3)
    for cap in (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT):
        assert av.capabilities & cap, cap
    # PX4 says it encodes parameters byte-wise; ArduCopter 4.7 claims no encoding bit
    assert bool(av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) \
        == rig.px4
    assert not av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert av.flight_sw_version >> 24 == (1 if rig.px4 else 4)
    assert c.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ACCEPTED
    c.wait("AUTOPILOT_VERSION", 3)
    c.drain()
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242) == ACCEPTED
    home = c.wait("HOME_POSITION", 3)
    assert home.latitude == round(v.home.lat * 1e7) and home.longitude == round(v.home.lon * 1e7)
    assert home.altitude == round(v.home.alt * 1000) and (home.x, home.y, home.z) == (0, 0, 0)
    assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) != ACCEPTED


def test_unknown_commands_are_unsupported(rig: Rig) -> None:
    c = rig.c
    for cmd in (mavlink.MAV_CMD_USER_1, mavlink.MAV_CMD_DO_SET_SERVO, 64000):
        assert c.command(cmd, 1, 2, 3) == UNSUPPORTED
        assert c.command_int(cmd, mavlink.MAV_FRAME_GLOBAL_INT, (0, 0, 0, 0), 0, 0, 0) \
            == UNSUPPORTED
    assert not rig.v.armed and rig.v.stats.rx_handler_errors == 0


def test_command_int_mode_arm_takeoff_reposition(rig: Rig) -> None:
    c, v = rig.c, rig.v
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    if rig.px4:
        c.param_set("MPC_TKO_SPEED", 3.0)
        c.param_set("MIS_TAKEOFF_ALT", 3.0)
    else:
        c.param_set("WPNAV_SPEED_UP", 800.0)
        guided = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_GUIDED, 0, 0)
        assert c.command_int(mavlink.MAV_CMD_DO_SET_MODE, 0, guided, 0, 0, 0) == ACCEPTED
    assert c.command_int(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, (1, 0, 0, 0), 0, 0, 0) \
        == ACCEPTED
    if not rig.px4:
        # Copter refuses a takeoff in a frame other than relative altitude
        assert c.command_int(mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_FRAME_LOCAL_NED,
                             (0, 0, 0, 0), 0, 0, 3.0) == mavlink.MAV_RESULT_DENIED
    assert c.command_int(mavlink.MAV_CMD_NAV_TAKEOFF, rel, (0, 0, 0, math.nan), 0, 0,
                         v.home.alt + 3.0 if rig.px4 else 3.0) == ACCEPTED
    deadline = time.monotonic() + 20
    while abs(v.altitude - 3.0) > 0.2:
        assert time.monotonic() < deadline, v.snapshot()
        time.sleep(0.1)
    # DO_REPOSITION 4 m north of home at 3 m (degE7 in x/y, relative altitude in z)
    lat = v.home.lat + 4.0 / 111_320.0
    assert c.command_int(mavlink.MAV_CMD_DO_REPOSITION, rel, (-1, 1, 0, math.nan),
                         round(lat * 1e7), round(v.home.lon * 1e7), 3.0) == ACCEPTED
    deadline = time.monotonic() + 20
    while abs(v.position_ned[0] - 4.0) > 0.3 or abs(v.position_ned[1]) > 0.3:
        assert time.monotonic() < deadline, v.snapshot()
        time.sleep(0.1)
    assert abs(v.altitude - 3.0) < 0.3
    assert v.mode == (PX4_HOLD if rig.px4 else AP_GUIDED)


# ---------------------------------------------------------------------------- parameters
def test_param_request_list_is_complete(rig: Rig) -> None:
    c = rig.c
    table = PX4_PARAMS if rig.px4 else ARDUPILOT_PARAMS
    c.mav.param_request_list_send(rig.v.sysid, 1)
    seen: dict[int, str] = {}
    deadline = time.monotonic() + 10
    while len(seen) < len(table):
        assert time.monotonic() < deadline, f"{len(seen)} of {len(table)} parameters"
        m = c.wait("PARAM_VALUE", 3)
        assert m.param_count == len(table)
        assert m.param_index not in seen, m
        seen[m.param_index] = m.param_id
    assert sorted(seen) == list(range(len(table)))
    assert [seen[i] for i in range(len(table))] == [s.name for s in table]


def test_param_read_by_name_and_index_set_echo_and_unknown(rig: Rig) -> None:
    c = rig.c
    table = PX4_PARAMS if rig.px4 else ARDUPILOT_PARAMS
    c.mav.param_request_read_send(rig.v.sysid, 1, b"", 3)
    by_index = c.wait("PARAM_VALUE", 3, lambda m: m.param_index == 3)
    assert by_index.param_id == table[3].name and by_index.param_type == table[3].ptype
    name = "MPC_XY_VEL_MAX" if rig.px4 else "GUID_TIMEOUT"
    m = c.param_get(name)
    assert m.param_value == next(s.default for s in table if s.name == name)
    # PX4 answers a request by name with the list index, ArduPilot with 65535
    named = [s.name for s in table].index(name) if rig.px4 else 65535
    assert m.param_index == named
    echo = c.param_set(name, 7.5)
    assert echo.param_value == 7.5 and echo.param_type == REAL32 and echo.param_index == named
    assert c.param_get(name).param_value == 7.5 and rig.v.params[name] == 7.5
    # an unknown name is not answered at all, by read or by set (as both firmwares)
    c.drain()
    c.mav.param_request_read_send(rig.v.sysid, 1, b"NO_SUCH_PARAM", -1)
    c.mav.param_request_read_send(rig.v.sysid, 1, b"", len(table) + 5)
    c.mav.param_set_send(rig.v.sysid, 1, b"NO_SUCH_PARAM", 1.0, REAL32)
    with pytest.raises(AssertionError, match="no PARAM_VALUE"):
        c.wait("PARAM_VALUE", 0.7)
    with pytest.raises(AssertionError, match="no STATUSTEXT"):
        c.wait("STATUSTEXT", 0.3)
    assert rig.v.stats.params_refused == 1
    # NaN is refused and the value stays: silently (ArduPilot), or PX4 echoes the kept value
    c.mav.param_set_send(rig.v.sysid, 1, name.encode(), math.nan, REAL32)
    if rig.px4:
        assert c.wait("PARAM_VALUE", 3, lambda m: m.param_id == name).param_value == 7.5
    else:
        with pytest.raises(AssertionError, match="no PARAM_VALUE"):
            c.wait("PARAM_VALUE", 0.7)
    assert rig.v.params[name] == 7.5 and rig.v.stats.params_refused == 2


def test_mission_request_list_and_timesync(rig: Rig) -> None:
    c = rig.c
    c.mav.mission_request_list_send(rig.v.sysid, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    mc = c.wait("MISSION_COUNT", 3)
    # ArduPilot counts home as item 0
    assert mc.count == (0 if rig.px4 else 1)
    assert mc.target_system == 255 and mc.target_component == 190
    c.mav.mission_request_list_send(rig.v.sysid, 1, mavlink.MAV_MISSION_TYPE_FENCE)
    if rig.px4:  # PX4 stores fences; ArduPilot answers as without its fence library
        assert c.wait("MISSION_COUNT", 3).mission_type == mavlink.MAV_MISSION_TYPE_FENCE
    else:
        assert c.wait("MISSION_ACK", 3).type == mavlink.MAV_MISSION_UNSUPPORTED
    ts1 = 123_456_789_012
    c.mav.timesync_send(0, ts1)
    reply = c.wait("TIMESYNC", 3, lambda m: m.ts1 == ts1)
    boot_ns = (time.monotonic() - rig.v.boot) * 1e9
    assert reply.tc1 > 0 and abs(reply.tc1 - boot_ns) < 2e9  # ns since the vehicle's boot
    c.mav.timesync_send(5, 6)  # a reply from somebody else is not answered
    with pytest.raises(AssertionError):
        c.wait("TIMESYNC", 0.5, lambda m: m.ts1 == 6)


# ---------------------------------------------------------------------------- state
def test_battery_drains_in_sys_status_and_battery_status(rig: Rig) -> None:
    c = rig.c
    c.param_set("BAT1_CAPACITY" if rig.px4 else "BATT_CAPACITY", 10.0,
                REAL32 if rig.px4 else mavlink.MAV_PARAM_TYPE_INT32)
    for mid in (1, 147):
        assert c.set_interval(mid, 10) == ACCEPTED
    if not rig.px4:
        assert c.set_mode_ardupilot(AP_GUIDED) == ACCEPTED
    before = c.wait("BATTERY_STATUS", 3)
    sys0 = c.wait("SYS_STATUS", 3)
    assert c.arm() == ACCEPTED  # 2 A on the ground: 10 mAh last 18 s
    time.sleep(2.0)
    c.drain()
    after = c.wait("BATTERY_STATUS", 3)
    sys1 = c.wait("SYS_STATUS", 3)
    assert after.current_consumed >= before.current_consumed + 1  # mAh
    assert after.battery_remaining <= before.battery_remaining - 8  # %
    assert sys1.battery_remaining <= sys0.battery_remaining - 8
    assert sys1.voltage_battery < sys0.voltage_battery and sys1.current_battery == 200  # cA
    assert after.voltages[0] == sys1.voltage_battery or abs(after.voltages[0]
                                                            - sys1.voltage_battery) < 50


def test_landed_state_and_position_target_echo(rig: Rig) -> None:
    c = rig.c
    for mid in (245, 85):
        assert c.set_interval(mid, 20) == ACCEPTED
    assert c.wait("EXTENDED_SYS_STATE", 3).landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    c.param_set("MPC_LAND_SPEED" if rig.px4 else "LAND_SPEED", 2.0 if rig.px4 else 200.0,
                REAL32 if rig.px4 else mavlink.MAV_PARAM_TYPE_INT16)
    fly(rig, 3.0)
    c.wait("EXTENDED_SYS_STATE", 5, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR)
    # a velocity setpoint comes back in POSITION_TARGET_LOCAL_NED (NED, type_mask kept)
    vel_mask = 0xDC7
    c.setpoint(vel_mask, vel=(0.5, -0.25, 0.0))
    pt = c.wait("POSITION_TARGET_LOCAL_NED", 3,
                lambda m: m.type_mask == vel_mask and m.vx == 0.5)
    assert pt.vy == -0.25 and pt.vz == 0.0 and pt.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert c.command(mavlink.MAV_CMD_NAV_LAND) == ACCEPTED
    c.wait("EXTENDED_SYS_STATE", 5,
           lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_LANDING)
    c.wait("EXTENDED_SYS_STATE", 15,
           lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND)


# ---------------------------------------------------------------------------- wire
def test_mavlink1_packets_are_accepted(rig: Rig) -> None:
    c, v = rig.c, rig.v
    enc = mavlink1.MAVLink(None, 255, 190)
    c.drain()
    c.send_raw(mavlink1.MAVLink_command_long_message(
        v.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(enc))
    ack = c.wait("COMMAND_ACK", 3, lambda m: m.command == mavlink.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == ACCEPTED
    c.wait("AUTOPILOT_VERSION", 3)
    c.send_raw(mavlink1.MAVLink_param_request_read_message(v.sysid, 1, b"SIM_DRAG", -1)
               .pack(enc))
    drag = c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "SIM_DRAG").param_value
    assert drag == pytest.approx(v.params["SIM_DRAG"], rel=1e-6)
    assert v.stats.by_type["PARAM_REQUEST_READ"] >= 1


def test_messages_for_another_system_are_ignored(rig: Rig) -> None:
    c, v = rig.c, rig.v
    before = v.stats.rx_not_for_us
    c.mav.command_long_send(v.sysid + 1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                            1, 21196, 0, 0, 0, 0, 0)
    c.mav.command_long_send(v.sysid, 50, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                            1, 21196, 0, 0, 0, 0, 0)
    c.mav.param_request_read_send(v.sysid + 1, 1, b"SIM_DRAG", -1)
    with pytest.raises(AssertionError):
        c.wait(["COMMAND_ACK", "PARAM_VALUE"], 0.8)
    assert v.stats.rx_not_for_us == before + 3 and not v.armed
    # broadcast (target 0) is for everybody
    c.mav.param_request_read_send(0, 0, b"SIM_DRAG", -1)
    c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "SIM_DRAG")


def test_bad_input_is_dropped_counted_and_survived(rig: Rig) -> None:
    c, v = rig.c, rig.v
    enc = mavlink.MAVLink(None, 255, 190)
    enc.robust_parsing = True
    good = mavlink.MAVLink_command_long_message(
        v.sysid, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(enc)
    s0 = v.stats.rx_truncated, v.stats.rx_bad_crc, v.stats.rx_unknown_msgid, v.stats.rx_dropped
    c.send_raw(good[:-4])  # truncated
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x5A
    c.send_raw(bytes(bad_crc))
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")  # a message id nobody defines
    c.send_raw(bytes(unknown))
    c.send_raw(bytes(range(256)) * 2)  # noise
    c.send_raw(b"")
    time.sleep(0.5)
    st = v.stats
    assert st.rx_truncated > s0[0] and st.rx_bad_crc > s0[1] and st.rx_unknown_msgid > s0[2]
    assert st.rx_dropped >= s0[3] + 4 and st.rx_handler_errors == 0
    # NaN and absurd setpoints are refused with a STATUSTEXT, and nothing moves
    if not rig.px4:
        assert c.set_mode_ardupilot(AP_GUIDED) == ACCEPTED
    rejected = st.setpoints_rejected
    c.accel_setpoint(math.nan, 0.0, 0.0)
    c.wait("STATUSTEXT", 3, lambda m: "refused" in m.text)
    c.setpoint(0xDF8, pos=(1e9, 0.0, -3.0))
    c.setpoint(0xDC7, vel=(0.0, math.inf, 0.0))
    time.sleep(0.3)
    assert st.setpoints_rejected == rejected + 3 and v.target.kind == "none"
    # and the vehicle still answers
    c.drain()
    c.send_raw(good)
    assert c.wait("COMMAND_ACK", 3, lambda m: m.command == mavlink.MAV_CMD_REQUEST_MESSAGE) \
        .result == ACCEPTED
