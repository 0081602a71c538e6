"""Real ground-control software flies the simulated vehicles: MAVProxy (PyPI ``MAVProxy``)
an ArduPilot one, MAVSDK (PyPI ``mavsdk``, the native C++ library it ships) a PX4 one."""

from __future__ import annotations

import asyncio
import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from vehicle_sim import Fleet, FleetConfig
from vehicle_sim.testing import TEST_BOOT_TIME, free_udp_ports

NO_BOOT = {"SIM_BOOT_TIME": TEST_BOOT_TIME}  # armable at once (the default boots as the firmware)

pytestmark = pytest.mark.protocol

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


class MavproxyProcess:
    """``mavproxy.py`` as a subprocess: commands on stdin, output lines in a queue."""

    def __init__(self, port: int, cwd: Path) -> None:
        env = {**os.environ, "HOME": str(cwd), "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{port}", "--no-state",
             "--default-modules=mode,arm,cmdlong", "--streamrate=4"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=cwd, env=env, start_new_session=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, command: str) -> None:
        """Type one command line into MAVProxy."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float) -> re.Match[str]:
        """The first output line (from now on) matching ``pattern``."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            self.output.append(line)
            if m := re.search(pattern, line):
                return m
        raise AssertionError(f"MAVProxy printed no {pattern!r} within {timeout} s:\n"
                             + "\n".join(self.output[-30:]))

    def close(self) -> None:
        """Stop MAVProxy and everything it started."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)


@pytest.fixture
def ardupilot_fleet() -> Iterator[Fleet]:
    with Fleet(FleetConfig(count=1, base_port=free_udp_ports(1), flavour="ardupilot",
                           params={"WPNAV_SPEED_UP": 500.0, **NO_BOOT})) as fleet:
        yield fleet


def test_mavproxy_guided_arm_takeoff_to_5m(ardupilot_fleet: Fleet, tmp_path: Path) -> None:
    v = ardupilot_fleet.vehicles[0]
    mp = MavproxyProcess(ardupilot_fleet.port(0), tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 30)
        mp.expect(r"online system 1", 10)
        # Copter streams nothing until asked; MAVProxy asks with REQUEST_DATA_STREAM when
        # its streamrate setting changes (else every 15 s)
        mp.send("set streamrate 10")
        mp.send("mode guided")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
        mp.send("arm throttle")
        mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 10)
        mp.send("takeoff 5")
        mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", 10)
        # MAVProxy's own telemetry: its last GLOBAL_POSITION_INT (relative_alt in mm)
        alt_mm = 0
        deadline = time.monotonic() + 30
        while alt_mm < 4800:
            assert time.monotonic() < deadline, f"MAVProxy saw {alt_mm} mm; {v.stats}"
            time.sleep(0.5)
            mp.send("status GLOBAL_POSITION_INT")
            with contextlib.suppress(AssertionError):  # nothing printed before the first one
                m = mp.expect(r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)", 3)
                alt_mm = int(m[1])
        assert alt_mm <= 5200
        # MAVProxy's prompt shows the vehicle's mode; the vehicle agrees with what it saw
        assert any(line.startswith("GUIDED>") for line in mp.output)
        assert v.mode_name == "GUIDED" and v.armed and abs(v.altitude - 5.0) < 0.3
        assert v.stats.by_type.get("REQUEST_DATA_STREAM", 0) >= 1
        assert v.params["SR0_POSITION"] == 10
    finally:
        mp.close()


async def _mavsdk_flight(port: int, fleet: Fleet) -> dict[str, float]:
    """MAVSDK's own flow: discover, set takeoff altitude, arm, take off, offboard (NED)."""
    # mavsdk >= 4: the native library and its asyncio wrapper (no mavsdk_server process)
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    v = fleet.vehicles[0]
    out: dict[str, float] = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK discovered no autopilot"
        assert await system.get_system_id() == v.sysid
        action, offboard = ActionAsync(system), OffboardAsync(system)
        telemetry = TelemetryAsync(system)
        await action.set_takeoff_altitude(4.0)  # MAVSDK sets MIS_TAKEOFF_ALT over PARAM_SET
        assert v.params["MIS_TAKEOFF_ALT"] == 4.0
        await action.arm()
        await action.takeoff()

        async def until(cond: object, what: str, timeout: float) -> None:
            deadline = time.monotonic() + timeout
            while not await cond():  # type: ignore[operator]
                assert time.monotonic() < deadline, f"MAVSDK: no {what}: {v.snapshot()}"
                await asyncio.sleep(0.2)

        async def high() -> bool:
            return (await telemetry.position()).relative_altitude_m > 3.7

        await until(high, "climb to 4 m", 30)
        out["alt"] = (await telemetry.position()).relative_altitude_m
        await asyncio.sleep(1.5)  # the takeoff ends and holds 4 m (zero acceleration keeps vz)
        # MAVSDK's own sequence: one setpoint, then start (PX4 needs a live signal only)
        await offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_acceleration_ned(AccelerationNed(1.5, 0.0, 0.0))

        async def offboard_mode() -> bool:
            return await telemetry.flight_mode() == FlightMode.OFFBOARD

        await until(offboard_mode, "OFFBOARD in its telemetry", 10)
        out["vn0"] = (await telemetry.velocity_ned()).north_m_s
        await asyncio.sleep(2.0)
        out["vn"] = (await telemetry.velocity_ned()).north_m_s
        out["sim_vn"] = v.velocity_ned[0]
        out["sim_alt"] = v.altitude
        await offboard.stop()
        out["mode_after"] = float(v.mode)
    return out


def test_mavsdk_discovers_px4_arms_takes_off_and_flies_offboard_acceleration() -> None:
    with Fleet(FleetConfig(count=1, base_port=free_udp_ports(1), flavour="px4",
                           params={"MPC_TKO_SPEED": 3.0, **NO_BOOT})) as fleet:
        v = fleet.vehicles[0]
        out = asyncio.run(asyncio.wait_for(_mavsdk_flight(fleet.port(0), fleet), 120))
    assert 3.7 < out["alt"] < 4.3
    # 1.5 m/s^2 north for 2 s: MAVSDK's telemetry and the simulator agree on the response
    # open loop as on PX4 SIH: the velocity rises toward a / SIM_DRAG (1.5 m/s), about
    # 0.9 m/s after 2 s (the firmware: 0.95 m/s after 1 m/s^2 for 3 s)
    assert out["vn"] > out["vn0"] + 0.5 and out["vn"] > 0.6, out
    assert abs(out["sim_vn"] - out["vn"]) < 0.8, out
    assert abs(out["sim_alt"] - 4.0) < 0.5, out
    assert out["mode_after"] == (4 << 16) | (3 << 24)  # offboard.stop() leaves for HOLD
    assert v.stats.rx_handler_errors == 0 and v.stats.by_type["SET_POSITION_TARGET_LOCAL_NED"] > 40
