"""Missions flown with the clients people have: MAVSDK's Mission plugin on a PX4 vehicle,
MAVSDK's MissionRaw on an ArduPilot one, and DroneKit (``dronekit2``) through its standard
script: connect, the ``is_armable`` loop, GUIDED, arm, takeoff, goto, a three-waypoint
mission in AUTO, RTL until disarmed."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Fleet, FleetConfig, Vehicle
from vehicle_sim.testing import TEST_BOOT_TIME, free_udp_ports

NO_BOOT = {"SIM_BOOT_TIME": TEST_BOOT_TIME}  # armable at once (the default boots as the firmware)

pytestmark = pytest.mark.protocol

NORTH = 9e-5  # deg of latitude: about 10 m


def _until(cond: Callable[[], bool], what: str, timeout: float, v: Vehicle) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"no {what} within {timeout} s: {v.snapshot()}"
        time.sleep(0.2)


async def _mavsdk_system(port: int) -> tuple[Any, Any]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = Mavsdk(config)
    await mavsdk.__aenter__()
    await mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}")
    system = await mavsdk.first_autopilot(timeout_s=30.0)
    assert system is not None, "MAVSDK discovered no autopilot"
    return mavsdk, system


async def _px4_mission(port: int, v: Vehicle) -> dict[str, object]:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan

    mavsdk, system = await _mavsdk_system(port)
    out: dict[str, object] = {}
    try:
        mission, action = MissionAsync(system), ActionAsync(system)
        items = [MissionItem(latitude_deg=v.home.lat + NORTH * (i + 1),
                             longitude_deg=v.home.lon, relative_altitude_m=5.0,
                             speed_m_s=4.0, is_fly_through=True, acceptance_radius_m=1.5)
                 for i in range(3)]
        await mission.upload_mission(MissionPlan(items))
        downloaded = await mission.download_mission()
        out["downloaded"] = [(round(i.latitude_deg, 6), round(i.relative_altitude_m, 1))
                             for i in downloaded.mission_items]
        await action.arm()
        await mission.start_mission()
        progress: list[tuple[int, int]] = []
        deadline = time.monotonic() + 90
        while not await mission.is_mission_finished():
            assert time.monotonic() < deadline, f"MAVSDK: mission not finished: {v.snapshot()}"
            p = await mission.mission_progress()
            if not progress or progress[-1] != (p.current, p.total):
                progress.append((p.current, p.total))
            await asyncio.sleep(0.2)
        p = await mission.mission_progress()
        progress.append((p.current, p.total))
        out["progress"] = progress
        out["north"] = v.position_ned[0]
        out["mode"] = v.mode_name
    finally:
        await mavsdk.__aexit__(None, None, None)
    return out


def test_mavsdk_mission_plugin_px4_upload_start_progress_to_last_item() -> None:
    with Fleet(FleetConfig(count=1, base_port=free_udp_ports(1), flavour="px4",
                           params=NO_BOOT)) as fleet:
        v = fleet.vehicles[0]
        out = asyncio.run(asyncio.wait_for(_px4_mission(fleet.port(0), v), 150))
    lat = [round(v.home.lat + NORTH * (i + 1), 6) for i in range(3)]
    assert out["downloaded"] == [(x, 5.0) for x in lat]
    currents = [c for c, _ in out["progress"]]
    assert currents == sorted(currents) and out["progress"][-1] == (3, 3), out
    assert abs(out["north"] - 30.0) < 3.0, out
    assert out["mode"] == "AUTO_MISSION"


async def _ardupilot_mission_raw(port: int, v: Vehicle) -> dict[str, object]:
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync

    mavsdk, system = await _mavsdk_system(port)
    out: dict[str, object] = {}
    try:
        raw = MissionRawAsync(system)
        rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        lat, lon = round(v.home.lat * 1e7), round(v.home.lon * 1e7)
        items = [MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 1, 1,
                             0, 0, 0, 0, lat, lon, v.home.alt, 0)]
        items += [MissionItem(1, rel, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 0, 5.0, 0)]
        items += [MissionItem(2 + i, rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                              lat + round(NORTH * 1e7) * (i + 1), lon, 5.0, 0) for i in range(2)]
        await raw.upload_mission(items)
        got = await raw.download_mission()
        out["downloaded"] = [(i.seq, i.command, i.x, i.z) for i in got]
    finally:
        await mavsdk.__aexit__(None, None, None)
    return out


def test_mavsdk_mission_raw_ardupilot_round_trip_keeps_home_as_item_zero() -> None:
    with Fleet(FleetConfig(count=1, base_port=free_udp_ports(1), flavour="ardupilot",
                           params=NO_BOOT)) as fleet:
        v = fleet.vehicles[0]
        out = asyncio.run(asyncio.wait_for(_ardupilot_mission_raw(fleet.port(0), v), 90))
    got = out["downloaded"]
    assert [g[:2] for g in got] == [(0, 16), (1, 22), (2, 16), (3, 16)]
    assert abs(got[0][3] - v.home.alt) < 0.01  # home, AMSL
    assert got[3][2] == round(v.home.lat * 1e7) + 2 * round(NORTH * 1e7)


def test_dronekit_standard_script_guided_goto_mission_rtl() -> None:
    """DroneKit's usual script. The ``is_armable`` loop needs EKF_STATUS_REPORT."""
    import dronekit
    from dronekit import Command, LocationGlobalRelative, VehicleMode

    with Fleet(FleetConfig(count=1, base_port=free_udp_ports(1), flavour="ardupilot",
                           params={"WPNAV_SPEED_UP": 500.0, **NO_BOOT})) as fleet:
        v = fleet.vehicles[0]
        dk = dronekit.connect(f"udpout:127.0.0.1:{fleet.port(0)}", wait_ready=True, timeout=60,
                              heartbeat_timeout=30)
        try:
            _until(lambda: dk.is_armable, "is_armable", 30, v)
            dk.mode = VehicleMode("GUIDED")
            _until(lambda: dk.mode.name == "GUIDED", "GUIDED", 10, v)
            dk.armed = True
            _until(lambda: dk.armed, "armed", 10, v)
            dk.simple_takeoff(5)
            _until(lambda: dk.location.global_relative_frame.alt >= 4.7, "5 m", 30, v)

            dk.simple_goto(LocationGlobalRelative(v.home.lat + 2 * NORTH, v.home.lon, 6))
            _until(lambda: math.dist(v.position_ned, (20.0, 0.0, -6.0)) < 1.5, "goto", 40, v)

            cmds = dk.commands
            cmds.download()
            cmds.wait_ready()
            assert dk.home_location is not None
            assert abs(dk.home_location.lat - v.home.lat) < 1e-5  # float32 MISSION_ITEM
            cmds.clear()
            rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
            for i in range(3):
                cmds.add(Command(0, 0, 0, rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0,
                                 v.home.lat + NORTH * (3 - i), v.home.lon + NORTH * i, 6))
            cmds.upload()
            dk.mode = VehicleMode("AUTO")
            _until(lambda: dk.mode.name == "AUTO", "AUTO", 10, v)
            last = (10.0, 2 * NORTH * 111_320 * math.cos(math.radians(v.home.lat)), -6.0)
            _until(lambda: dk.commands.next == 3 and math.dist(v.position_ned, last) < 2.5,
                   "the last waypoint", 90, v)
            time.sleep(2.0)  # ArduCopter holds in AUTO at the end of the mission
            assert dk.mode.name == "AUTO" and dk.armed
            assert math.dist(v.position_ned, last) < 2.5

            dk.mode = VehicleMode("RTL")
            _until(lambda: not dk.armed, "disarm after RTL", 120, v)
            assert math.hypot(v.position_ned[0], v.position_ned[1]) < 1.5
        finally:
            dk.close()
