"""The MAVLink link against simulated ArduPilot and PX4 vehicles (vehicle_sim in-process)."""

from __future__ import annotations

import socket
import time

import pytest
from agent_support import fleet, wait_until
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link import CommandRejected, ConnectError, MavlinkLink
from vehicle_sim.testing import free_udp_ports

pytestmark = pytest.mark.protocol


@pytest.mark.parametrize("flavour,autopilot", [("ardupilot", 3), ("px4", 12)])
def test_connect_detects_flavour_and_streams(flavour: str, autopilot: int) -> None:
    with fleet(flavour, sysid_base=4) as sim:
        link = MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", command_timeout=0.5)
        try:
            assert link.wait_heartbeat(10.0) == 4
            assert link.autopilot == autopilot and link.flavour == flavour
            assert link.mode and not link.armed
            assert link.wait(link.request_interval(
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0)) == 0
            start = link.stats.counts.get("GLOBAL_POSITION_INT", 0)
            time.sleep(1.0)
            link.poll()
            rate = link.stats.counts["GLOBAL_POSITION_INT"] - start
            assert rate >= 35, f"GLOBAL_POSITION_INT at {rate} Hz, asked 50"
            assert link.fix is not None and link.fix_time is not None
            assert abs(link.fix_time - time.time()) < 0.5
        finally:
            link.close()


def test_ardupilot_refused_takeoff_names_command_result_and_sysid() -> None:
    with fleet("ardupilot", sysid_base=7) as sim:
        link = MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", command_timeout=0.5)
        try:
            link.wait_heartbeat(10.0)
            link.wait(link.set_mode("GUIDED"))
            with pytest.raises(CommandRejected) as info:
                link.wait(link.takeoff(10.0))  # disarmed: Copter refuses
            err = info.value
            assert err.command == mavlink.MAV_CMD_NAV_TAKEOFF and err.sysid == 7
            assert err.result != mavlink.MAV_RESULT_ACCEPTED
            text = str(err)
            assert "MAV_CMD_NAV_TAKEOFF" in text and "vehicle 7" in text
            assert mavlink.enums["MAV_RESULT"][err.result].name in text
        finally:
            link.close()


def test_ardupilot_guided_arm_takeoff_and_guid_options() -> None:
    with fleet("ardupilot") as sim:
        link = MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", command_timeout=0.5)
        try:
            link.wait_heartbeat(10.0)
            link.wait(link.request_interval(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20.0))
            link.wait(link.param_set("GUID_OPTIONS", 48, mavlink.MAV_PARAM_TYPE_INT32))
            assert link.wait(link.param_read("GUID_OPTIONS")) == 48
            link.wait(link.set_mode("GUIDED"))
            link.wait(link.arm())
            link.wait(link.takeoff(5.0))
            wait_until(lambda: (link.poll(), link.fix is not None
                                and link.fix.relative_alt > 4.5)[1], 20.0, "take-off")
            assert link.armed and link.mode == "GUIDED"
        finally:
            link.close()


def test_px4_offboard_without_setpoints_refuses_arming_then_arms() -> None:
    with fleet("px4", sysid_base=9) as sim:
        link = MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", command_timeout=0.5)
        try:
            link.wait_heartbeat(10.0)
            link.wait(link.set_mode("OFFBOARD"))  # disarmed, PX4 enters any mode
            with pytest.raises(CommandRejected, match=r"MAV_CMD_COMPONENT_ARM_DISARM refused "
                                                      r"by vehicle 9: MAV_RESULT_"):
                link.wait(link.arm())
            end = time.monotonic() + 1.5  # the agent's prestream (PX4 itself needs a live signal)
            while time.monotonic() < end:
                link.send_accel_ned([0.0, 0.0, 0.0])
                link.poll()
                time.sleep(0.05)
            pending = link.arm()
            while not pending.done:
                link.send_accel_ned([0.0, 0.0, 0.0])
                link.poll()
                time.sleep(0.05)
            pending.check()
            wait_until(lambda: (link.poll(), link.armed and link.in_control_mode)[1], 5.0)
            assert link.mode == "OFFBOARD"
        finally:
            link.close()


def test_udpin_hears_a_vehicle_streaming_to_it() -> None:
    port = free_udp_ports(1)
    with fleet("ardupilot", sysid_base=2, outs=[("127.0.0.1", port)]):
        link = MavlinkLink(f"udpin:127.0.0.1:{port}", command_timeout=0.5)
        try:
            assert link.wait_heartbeat(10.0) == 2
            assert link.wait(link.set_mode("LOITER")) == 0  # udpin answers the sender
        finally:
            link.close()


def test_garbage_datagrams_are_counted_not_fatal() -> None:
    with fleet("ardupilot") as sim:
        link = MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", command_timeout=0.5)
        try:
            link.wait_heartbeat(10.0)
            local = link.master.port.getsockname()
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
                for payload in (b"\xfd\x09garbage", b"\xfe" * 300, bytes(range(256)), b""):
                    junk.sendto(payload, local)
            for _ in range(20):
                link.poll()
                time.sleep(0.01)
            assert link.stats.bad_data >= 1
            assert link.wait(link.set_mode("GUIDED")) == 0  # still working
        finally:
            link.close()


def test_bad_connection_string_is_a_connect_error() -> None:
    with pytest.raises(ConnectError, match="cannot open MAVLink connection"):
        MavlinkLink("/dev/does-not-exist-ttyACM9,921600")
