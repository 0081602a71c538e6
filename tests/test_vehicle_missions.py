"""Missions over real UDP with raw pymavlink, both flavours: round trips, broken transfers,
flying AUTO / AUTO.MISSION to the end, and ArduPilot's guided goto (MISSION_ITEM current 2).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.testing import Client, VehiclePool, running_fleet

pytestmark = pytest.mark.protocol

REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WP = mavlink.MAV_CMD_NAV_WAYPOINT
AP_AUTO, AP_GUIDED = 3, 4
PX4_AUTO, PX4_MISSION = 4, 4
REQUESTS = ["MISSION_REQUEST", "MISSION_REQUEST_INT"]


@pytest.fixture(scope="module")
def ap_pool() -> Iterator[VehiclePool]:
    with running_fleet(12, "ardupilot", params={"WPNAV_SPEED_UP": 500.0}) as fleet:
        yield VehiclePool(fleet)


@pytest.fixture(scope="module")
def px4_pool() -> Iterator[VehiclePool]:
    with running_fleet(12, "px4") as fleet:
        yield VehiclePool(fleet)


@pytest.fixture(params=["ardupilot", "px4"])
def link(request: pytest.FixtureRequest, ap_pool: VehiclePool,
         px4_pool: VehiclePool) -> Iterator[tuple[Client, Vehicle]]:
    pool = ap_pool if request.param == "ardupilot" else px4_pool
    with pool.client() as cv:
        yield cv


def _wait(c: Client, mtype: str, timeout: float, cond: Any = None) -> Any:
    """``c.wait`` that keeps sending the GCS heartbeat (1 Hz), as a ground station does: a
    vehicle forgets a silent peer."""
    deadline = time.monotonic() + timeout
    while True:
        c.heartbeat()
        try:
            return c.wait(mtype, 1.0, cond)
        except AssertionError:
            if time.monotonic() > deadline:
                raise


def _items(v: Vehicle, n: int = 3, alt: float = 5.0) -> list[tuple[int, int, float, int]]:
    """(x, y, z, command) of ``n`` waypoints 10 m apart north of home, after ArduPilot's
    home placeholder."""
    lat0, lon0 = v.home.lat, v.home.lon
    wps = [(round((lat0 + 9e-5 * (i + 1)) * 1e7), round(lon0 * 1e7), alt, WP) for i in range(n)]
    return ([(0, 0, 0.0, WP), *wps]) if not v.px4 else wps


def _item_msg(c: Client, seq: int, spec: tuple[int, int, float, int], p1: float = 0.0,
              p2: float = 0.0, current: int = 0) -> Any:
    x, y, z, cmd = spec
    return mavlink.MAVLink_mission_item_int_message(c.target_system, 1, seq, REL, cmd, current,
                                                    1, p1, p2, 0, 0, x, y, z, 0)


def _upload(c: Client, specs: list[tuple[int, int, float, int]]) -> Any:
    """Upload by answering each request; the final MISSION_ACK."""
    c.mav.mission_count_send(c.target_system, 1, len(specs), 0)
    return _answer(c, specs)


def _answer(c: Client, specs: list[tuple[int, int, float, int]]) -> Any:
    """Answer each item request of an upload under way; the final MISSION_ACK."""
    while True:
        msg = c.wait([*REQUESTS, "MISSION_ACK"], 5)
        if msg.get_type() == "MISSION_ACK":
            return msg
        c.mav.send(_item_msg(c, msg.seq, specs[msg.seq]))


def _download(c: Client, int_form: bool = True) -> list[Any]:
    c.mav.mission_request_list_send(c.target_system, 1, 0)
    n = c.wait("MISSION_COUNT").count
    out = []
    for seq in range(n):
        if int_form:
            c.mav.mission_request_int_send(c.target_system, 1, seq, 0)
            out.append(c.wait("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
        else:
            c.mav.mission_request_send(c.target_system, 1, seq, 0)
            out.append(c.wait("MISSION_ITEM", cond=lambda m, s=seq: m.seq == s))
    c.mav.mission_ack_send(c.target_system, 1, mavlink.MAV_MISSION_ACCEPTED, 0)
    return out


def test_upload_download_clear_round_trip(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    specs = _items(v)
    assert _upload(c, specs).type == mavlink.MAV_MISSION_ACCEPTED
    got = _download(c)
    first = 0 if v.px4 else 1
    assert [(m.x, m.y, m.z, m.command) for m in got[first:]] == specs[first:]
    if not v.px4:  # ArduPilot: item 0 is home, AMSL in the global frame
        assert got[0].frame == mavlink.MAV_FRAME_GLOBAL and abs(got[0].z - v.home.alt) < 0.01
        assert abs(got[0].x - v.home.lat * 1e7) <= 1
    legacy = _download(c, int_form=False)
    assert abs(legacy[-1].x - specs[-1][0] / 1e7) < 1e-5
    c.mav.mission_clear_all_send(c.target_system, 1, 0)
    assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    c.mav.mission_request_list_send(c.target_system, 1, 0)
    assert c.wait("MISSION_COUNT").count == 0


def test_out_of_order_requests(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    _upload(c, _items(v))
    c.mav.mission_request_list_send(c.target_system, 1, 0)
    n = c.wait("MISSION_COUNT").count
    if not v.px4:  # ArduPilot answers any item in any order
        for seq in (n - 1, 1, 2):
            c.mav.mission_request_int_send(c.target_system, 1, seq, 0)
            assert c.wait("MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s).seq == seq
        c.mav.mission_request_int_send(c.target_system, 1, n + 3, 0)
        assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    else:  # PX4: the next or the repeated item only
        c.mav.mission_request_int_send(c.target_system, 1, 0, 0)
        c.wait("MISSION_ITEM_INT")
        c.mav.mission_request_int_send(c.target_system, 1, 2, 0)
        assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ERROR
        c.wait("STATUSTEXT", cond=lambda m: "Req. WP was unexpected" in m.text)


def test_silent_upload_is_re_requested_then_given_up(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    c.mav.mission_count_send(c.target_system, 1, 2, 0)
    first = c.wait(REQUESTS)
    again = c.wait(REQUESTS, 5)
    assert (first.seq, again.seq) == (0, 0)
    assert again.get_type() == ("MISSION_REQUEST_INT" if v.px4 else "MISSION_REQUEST")
    if v.px4:
        c.wait("STATUSTEXT", 15, lambda m: m.text.startswith("Operation timeout"))
    else:
        ack = c.wait("MISSION_ACK", 15)
        assert ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert _upload(c, _items(v, 1)).type == mavlink.MAV_MISSION_ACCEPTED  # not stuck


def test_cancelled_upload(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    specs = _items(v, 2)
    _upload(c, specs)
    c.mav.mission_count_send(c.target_system, 1, 4, 0)
    c.wait(REQUESTS)
    if v.px4:  # PX4 drops the transfer on the peer's cancel and keeps the old mission
        c.mav.mission_ack_send(c.target_system, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0)
        assert [m.x for m in _download(c)] == [s[0] for s in specs]
    else:  # ArduPilot restarts on a new MISSION_COUNT from the same peer
        c.mav.mission_count_send(c.target_system, 1, len(specs), 0)
        assert _answer(c, specs).type == mavlink.MAV_MISSION_ACCEPTED
        c.mav.mission_request_list_send(c.target_system, 1, 0)
        assert c.wait("MISSION_COUNT").count == len(specs)


def test_fence_and_rally(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    c.mav.mission_request_list_send(c.target_system, 1, mavlink.MAV_MISSION_TYPE_FENCE)
    if v.px4:
        assert c.wait("MISSION_COUNT").mission_type == mavlink.MAV_MISSION_TYPE_FENCE
    else:
        ack = c.wait("MISSION_ACK")
        assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED


def _fly_mission(c: Client, v: Vehicle) -> list[int]:
    """Upload takeoff, three waypoints and a land, fly them; the reached sequence numbers."""
    specs = _items(v, 3)
    lat0, lon0 = v.home.lat, v.home.lon
    takeoff = (0, 0, 5.0, mavlink.MAV_CMD_NAV_TAKEOFF)
    land = (round((lat0 + 2.7e-4) * 1e7), round(lon0 * 1e7), 0.0, mavlink.MAV_CMD_NAV_LAND)
    first = 0 if v.px4 else 1
    mission = [*specs[:first], takeoff, *specs[first:], land]
    assert _upload(c, mission).type == mavlink.MAV_MISSION_ACCEPTED
    if v.px4:
        assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert c.set_mode_px4(PX4_AUTO, PX4_MISSION) == mavlink.MAV_RESULT_ACCEPTED
    else:
        assert c.set_mode_ardupilot(AP_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
        assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert c.set_mode_ardupilot(AP_AUTO) == mavlink.MAV_RESULT_ACCEPTED
    reached: list[int] = []
    while not reached or reached[-1] != len(mission) - 1:
        reached.append(_wait(c, "MISSION_ITEM_REACHED", 60).seq)
    hb = _wait(c, "HEARTBEAT", 20, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return reached


def test_mission_flown_to_its_end(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    reached = _fly_mission(c, v)
    first = 0 if v.px4 else 1
    assert sorted(set(reached)) == list(range(first, first + 5))
    assert v.landed and abs(v.position_ned[0] - 30.0) < 3.0


def test_auto_refused_without_takeoff_on_the_ground(ap_pool: VehiclePool) -> None:
    with ap_pool.client() as (c, v):
        _upload(c, _items(v, 2))
        assert c.set_mode_ardupilot(AP_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
        assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert c.set_mode_ardupilot(AP_AUTO) != mavlink.MAV_RESULT_ACCEPTED
        c.wait("STATUSTEXT", cond=lambda m: "Missing Takeoff Cmd" in m.text)
        c.disarm(force=True)


def test_guided_goto_with_mission_item(ap_pool: VehiclePool, px4_pool: VehiclePool) -> None:
    with ap_pool.client() as (c, v):
        assert c.set_mode_ardupilot(AP_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
        assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
        c.wait_alt(5.0, 20)
        target = (round((v.home.lat + 1.8e-4) * 1e7), round(v.home.lon * 1e7), 8.0, WP)
        c.mav.send(_item_msg(c, 0, target, current=2))
        assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
        _wait(c, "GLOBAL_POSITION_INT", 30, lambda m: abs(m.lat - target[0]) < 20
              and abs(m.relative_alt - 8000) < 400)
    with px4_pool.client() as (c, v):
        c.mav.send(_item_msg(c, 0, _items(v, 1)[0], current=2))
        assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ERROR
        c.wait("STATUSTEXT", cond=lambda m: "IGN MISSION_ITEM" in m.text)


def test_write_partial_list(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    specs = _items(v, 3)
    assert _upload(c, specs).type == mavlink.MAV_MISSION_ACCEPTED
    c.mav.mission_write_partial_list_send(c.target_system, 1, 2, 2, 0)
    if v.px4:  # mavlink_mission.cpp has no handler: the message is ignored
        assert not c.collect(1.5, [*REQUESTS, "MISSION_ACK"])
        assert [m.x for m in _download(c)] == [s[0] for s in specs]
        return
    # ArduPilot requests items start..end (inclusive) and writes them through
    moved = (specs[2][0] + 900, specs[2][1], 12.0, WP)
    assert c.wait(REQUESTS).seq == 2
    c.mav.send(_item_msg(c, 2, moved))
    assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    got = _download(c)
    assert len(got) == len(specs) and (got[2].x, got[2].z) == (moved[0], moved[2])
    assert (got[3].x, got[1].x) == (specs[3][0], specs[1][0])
    c.mav.mission_write_partial_list_send(c.target_system, 1, 2, len(specs) + 3, 0)
    assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ERROR
    c.wait("STATUSTEXT", cond=lambda m: "Flight plan update rejected" in m.text)
    c.mav.mission_write_partial_list_send(c.target_system, 1, 0, 0,
                                          mavlink.MAV_MISSION_TYPE_FENCE)
    assert c.wait("MISSION_ACK").type == mavlink.MAV_MISSION_UNSUPPORTED


def test_do_set_mission_current(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    cmd = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
    specs = _items(v, 3)
    missing = mavlink.MAV_RESULT_FAILED if v.px4 else mavlink.MAV_RESULT_DENIED
    assert c.command(cmd, 2) == missing  # no mission yet
    _upload(c, specs)
    assert c.command(cmd, 2) == mavlink.MAV_RESULT_ACCEPTED
    c.wait("MISSION_CURRENT", cond=lambda m: m.seq == 2)
    assert c.command(cmd, len(specs) + 4) == missing
    if v.px4:  # navigator: param2 is a MAV_BOOL, param1 -1 keeps the current item
        assert c.command(cmd, 1, 0.5) == mavlink.MAV_RESULT_DENIED
        assert c.command(cmd, -1) == mavlink.MAV_RESULT_ACCEPTED
    c.mav.mission_request_list_send(c.target_system, 1, 0)
    c.wait("MISSION_COUNT")
    c.mav.mission_request_int_send(c.target_system, 1, 2, 0)
    if not v.px4:
        assert c.wait("MISSION_ITEM_INT", cond=lambda m: m.seq == 2).seq == 2


def test_mission_start_command(link: tuple[Client, Vehicle]) -> None:
    c, v = link
    cmd = mavlink.MAV_CMD_MISSION_START
    lat0, lon0 = v.home.lat, v.home.lon
    takeoff = (round(lat0 * 1e7), round(lon0 * 1e7), 5.0, mavlink.MAV_CMD_NAV_TAKEOFF)
    specs = _items(v, 1)
    first = 0 if v.px4 else 1
    mission = [*specs[:first], takeoff, *specs[first:]]
    if v.px4:  # commander: no valid mission, denied with its text
        assert c.command(cmd, 0, 0) == mavlink.MAV_RESULT_DENIED
        c.wait("STATUSTEXT", cond=lambda m: "Mission start denied" in m.text)
        _upload(c, mission)
        assert c.command(cmd, len(mission) + 2, 0) == mavlink.MAV_RESULT_DENIED
        assert c.command(cmd, 0, 0) == mavlink.MAV_RESULT_ACCEPTED  # AUTO.MISSION, armed
        assert v.armed and v.mode_name == "AUTO_MISSION"
    else:  # ArduCopter: first / last item unsupported; AUTO, the mission started
        assert c.command(cmd, 1, 0) == mavlink.MAV_RESULT_DENIED
        _upload(c, mission)
        assert c.set_mode_ardupilot(AP_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
        assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(cmd, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        assert v.mode_name == "AUTO"
    assert _wait(c, "MISSION_ITEM_REACHED", 40).seq == first
