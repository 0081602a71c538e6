"""Transport of the simulated vehicles: many peers answered and bounded, silent peers
forgotten, ``--out`` endpoints, tlogs pymavlink can read, many vehicles on one loop."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Fleet, FleetConfig
from vehicle_sim.testing import Client, free_udp_ports

pytestmark = pytest.mark.protocol


def heard(c: Client, seconds: float) -> bool:
    """True if ``c`` received any HEARTBEAT within ``seconds``."""
    try:
        c.wait("HEARTBEAT", seconds)
    except AssertionError:
        return False
    return True


def test_peers_are_answered_bounded_and_forgotten() -> None:
    base = free_udp_ports(1)
    cfg = FleetConfig(count=1, base_port=base, max_peers=3, peer_timeout=2.0)
    with Fleet(cfg) as fleet:
        v = fleet.vehicles[0]
        clients = [Client(base) for _ in range(5)]
        try:
            for c in clients:
                c.heartbeat()  # in order: the first three are taken
                time.sleep(0.05)
            assert all(heard(c, 3) for c in clients[:3])
            assert len(v.peers) == 3 and v.stats.rx_peer_rejected == 4  # 2 each
            for c in clients:
                c.heartbeat()
            assert not any(heard(c, 0.6) for c in clients[3:])
            assert v.stats.rx_peer_rejected == 6
            # each accepted peer gets its own replies
            for c in clients[:3]:
                result = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
                assert result == mavlink.MAV_RESULT_ACCEPTED
            # the first three fall silent and are forgotten; the others are then answered
            for c in clients[:3]:
                c.close()
            deadline = time.monotonic() + 5
            while v.peers and time.monotonic() < deadline:
                time.sleep(0.1)
            assert not v.peers
            for c in clients[3:]:
                c.drain()
                c.heartbeat()
            assert all(heard(c, 3) for c in clients[3:])
        finally:
            for c in clients:
                c.close()


def test_out_endpoints_receive_every_vehicle_and_may_command() -> None:
    base = free_udp_ports(3)
    out_port = base + 2
    cfg = FleetConfig(count=2, base_port=base, outs=[("127.0.0.1", out_port)])
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", source_system=255)
    try:
        with Fleet(cfg) as fleet:
            sysids: set[int] = set()
            deadline = time.monotonic() + 5
            while sysids != {1, 2} and time.monotonic() < deadline:
                m = listener.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if m is not None:
                    sysids.add(m.get_srcSystem())
            assert sysids == {1, 2}  # streamed although the endpoint never spoke first
            assert all(not v.peers for v in fleet.vehicles)
            # the out endpoint's own commands are answered (and it does not take a peer slot)
            listener.mav.command_long_send(2, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148,
                                           0, 0, 0, 0, 0, 0)
            ack = listener.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.get_srcSystem() == 2
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            assert not fleet.vehicle(2).peers
    finally:
        listener.close()


def test_tlogs_are_readable_by_pymavlink(tmp_path: Path) -> None:
    base = free_udp_ports(2)
    cfg = FleetConfig(count=2, base_port=base, flavour="px4", tlog_dir=tmp_path / "logs")
    t0 = time.time()
    with Fleet(cfg) as fleet, Client(fleet.port(1), target_system=2) as c:
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == mavlink.MAV_RESULT_ACCEPTED
        time.sleep(1.5)
    t1 = time.time()
    for sysid in (1, 2):
        path = tmp_path / "logs" / f"vehicle_{sysid}.tlog"
        log = mavutil.mavlink_connection(str(path))
        types: dict[str, int] = {}
        last = 0.0
        while (m := log.recv_match()) is not None:
            types[m.get_type()] = types.get(m.get_type(), 0) + 1
            stamp = m._timestamp
            assert t0 - 1 <= stamp <= t1 + 1 and stamp >= last  # µs stamps, in order
            last = stamp
        log.close()
        assert types.get("HEARTBEAT", 0) >= 1 and types.get("ATTITUDE", 0) >= 10, types
        assert types.get("BAD_DATA", 0) == 0
        if sysid == 2:
            # what the vehicle heard is logged too, as MAVProxy's tlogs do
            assert types.get("COMMAND_LONG") == 1 and types.get("AUTOPILOT_VERSION") == 1


def test_many_vehicles_share_one_loop_and_keep_their_ports() -> None:
    n = 30
    base = free_udp_ports(n)
    with Fleet(FleetConfig(count=n, base_port=base, sysid_base=100)):
        socks = []
        try:
            enc = mavlink.MAVLink(None, 255, 190)
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.settimeout(3.0)
                s.sendto(mavlink.MAVLink_param_request_read_message(
                    100 + k, 1, b"SYSID_THISMAV", -1).pack(enc), ("127.0.0.1", base + k))
                socks.append(s)
            parser = mavlink.MAVLink(None)
            for k, s in enumerate(socks):
                value = None
                while value is None:
                    for m in parser.parse_buffer(s.recv(2048)) or []:
                        if m.get_type() == "PARAM_VALUE":
                            value = (m.get_srcSystem(), m.param_value)
                assert value == (100 + k, 100 + k)
        finally:
            for s in socks:
                s.close()
