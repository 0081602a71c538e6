"""MavlinkLink's tlog: every message received, timestamped, also over UDP."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from swarm_bridge.link import MavlinkLink
from vehicle_sim.testing import free_udp_ports

pytestmark = pytest.mark.protocol


def test_messages_received_over_udp_are_recorded(tmp_path: Path) -> None:
    port = free_udp_ports(1)
    path = tmp_path / "vehicle.tlog"
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", tlog=path)
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=7,
                                        source_component=1)
    try:
        deadline = time.monotonic() + 10.0
        while link.sysid is None and time.monotonic() < deadline:
            sender.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR,
                                      mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 0)
            link.poll()
            time.sleep(0.05)
        assert link.sysid == 7
    finally:
        link.close()
        sender.close()
    log = mavutil.mavlink_connection(str(path))
    heartbeat = log.recv_match(type="HEARTBEAT")
    log.close()
    assert heartbeat is not None and heartbeat.get_srcSystem() == 7
    assert heartbeat.custom_mode == 4
    assert abs(heartbeat._timestamp - time.time()) < 60.0
