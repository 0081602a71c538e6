"""MAVLink 2 signing on the agent's link, against a signing peer over UDP: everything it
sends is signed, unsigned and forged messages are dropped and counted, a forged packet
cannot jam the vehicle's stream, and the timestamp survives a restart with the clock
set back. Also: the link speaks MAVLink 2 without setting ``MAVLINK20`` in the process
environment (issue 9 item 6)."""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavsign
from swarm_bridge.link import MavlinkLink
from vehicle_sim.testing import free_udp_ports

pytestmark = pytest.mark.protocol
KEY = bytes.fromhex("5a" * 32)
N = 30


class SigningPeer:
    """A UDP autopilot stand-in (sysid 1, comp 1) that signs its 5 Hz heartbeats with
    ``key`` (``None``: unsigned), checks what it receives with the anti-jam guard, and
    takes a new key from SETUP_SIGNING unless ``armed`` (as PX4)."""

    def __init__(self, key: bytes | None = KEY, armed: bool = False) -> None:
        self.port = free_udp_ports(1)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}",
                                               source_system=1, source_component=1)
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.conn.mav = mavlink.MAVLink(self.conn, srcSystem=1, srcComponent=1)
        self.conn.mav.robust_parsing = True
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=3)
            mavsign.install_guard(self.conn.mav)
        self.armed = armed
        self.received: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = 0.0
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.received.append(msg.get_type())
                if msg.get_type() == "SETUP_SIGNING" and not self.armed:
                    self.conn.setup_signing(bytes(msg.secret_key), sign_outgoing=True,
                                            link_id=3, initial_timestamp=msg.initial_timestamp)
                    mavsign.install_guard(self.conn.mav)
            if time.monotonic() - last > 0.2 and self.conn.clients:
                last = time.monotonic()
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR,
                                             mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)

    @property
    def good(self) -> int:
        return self.conn.mav.signing.goodsig_count

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.conn.close()


@pytest.fixture
def peer():
    p = SigningPeer()
    yield p
    p.close()


def _wait(predicate, timeout: float, link: MavlinkLink | None = None) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, "condition not met in time"
        if link is not None:
            link.poll()
        time.sleep(0.01)


def _frame(sysid: int, comp: int, *, key: bytes | None, link_id: int = 3,
           timestamp: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=comp)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp
    return bytes(mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                      mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 3).pack(mav))


def test_signed_link_flies_commands_to_a_signed_peer(peer):
    link = MavlinkLink(f"udpout:127.0.0.1:{peer.port}", sysid=1, signing_key=KEY)
    try:
        link.wait_heartbeat(timeout=20)
        assert link.signing and link.flavour == "ardupilot"
        link.send_accel_ned(np.array([0.1, 0.0, 0.0]))
        _wait(lambda: "SET_POSITION_TARGET_LOCAL_NED" in peer.received, 10, link)
        assert peer.conn.mav.signing.badsig_count == 0 and peer.good >= 2
        assert link.stats.signature_rejected == 0
    finally:
        link.close()


def test_unsigned_and_forged_messages_are_dropped_and_the_stream_is_not_jammed(peer):
    link = MavlinkLink(f"udpout:127.0.0.1:{peer.port}", sysid=1, signing_key=KEY)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        link.wait_heartbeat(timeout=20)
        target = link.master.port.getsockname()
        future = link.master.mav.signing.timestamp + 3600 * 100_000
        for i in range(N):   # unsigned, wrong key, and the jam: real key's stream, no key
            attacker.sendto(_frame(1, 1, key=None), target)
            attacker.sendto(_frame(1, 1, key=bytes(32), timestamp=future + i), target)
            forged = bytearray(_frame(1, 1, key=KEY, timestamp=future + i))
            forged[-1] ^= 0xFF   # the attacker cannot compute the signature
            attacker.sendto(bytes(forged), target)
        _wait(lambda: link.stats.signature_rejected >= 3 * N, 10, link)
        genuine = link.stats.received   # the peer's signed heartbeats, still accepted
        _wait(lambda: link.stats.received >= genuine + 5, 10, link)
        assert link.stats.signature_rejected == 3 * N   # none of the 90 got through
        assert link.mode == "GUIDED"   # custom_mode 4 from the peer, never the forged 6
        print(f"\nlink: rejected {link.stats.signature_rejected} of {3 * N} unsigned/forged; "
              "genuine heartbeats still accepted after the jam attempt")
    finally:
        attacker.close()
        link.close()


def test_timestamp_never_goes_back_across_a_restart(peer, tmp_path):
    store = mavsign.TimestampStore(tmp_path / "link.ts")
    first = MavlinkLink(f"udpout:127.0.0.1:{peer.port}", sysid=1, signing_key=KEY,
                        signing_timestamps=store)
    try:
        first.wait_heartbeat(timeout=20)
        _wait(lambda: peer.good >= 3, 10, first)
        # the vehicle received a timestamp past now (e.g. the link's clock was ahead)
        first.master.mav.signing.timestamp += 3600 * 100_000
        first.send_accel_ned(np.zeros(3))
    finally:
        first.close()
    used = store.load()
    assert used > mavsign.signing_timestamp(time.time()) + 3000 * 100_000
    accepted = peer.good
    second = MavlinkLink(f"udpout:127.0.0.1:{peer.port}", sysid=1, signing_key=KEY,
                         signing_timestamps=store, wall=lambda: time.time() - 86400.0)
    try:
        second.wait_heartbeat(timeout=20)
        assert second.master.mav.signing.timestamp > used
        _wait(lambda: peer.good >= accepted + 3, 10, second)   # not refused as old
    finally:
        second.close()


def test_link_speaks_mavlink2_without_touching_the_environment(monkeypatch, peer):
    monkeypatch.delenv("MAVLINK20", raising=False)
    link = MavlinkLink(f"udpout:127.0.0.1:{peer.port}", sysid=1)
    try:
        assert "MAVLINK20" not in os.environ
        assert link.master.WIRE_PROTOCOL_VERSION == "2.0"
        packed = link.master.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(link.master.mav)
        assert packed[0] == mavlink.PROTOCOL_MARKER_V2
    finally:
        link.close()


@pytest.mark.parametrize("start", [None, KEY])
def test_provision_gives_the_vehicle_a_new_key(tmp_path, start):
    from swarm_bridge.keys.provision import provision

    vehicle = SigningPeer(key=start)
    try:
        new = mavsign.new_key()
        assert provision(f"udpout:127.0.0.1:{vehicle.port}", new, current=start) == 1
        assert vehicle.conn.mav.signing.secret_key == new
    finally:
        vehicle.close()


def test_provision_reports_a_refusal():
    from swarm_bridge.keys.provision import ProvisionError, provision

    vehicle = SigningPeer(key=None, armed=True)
    try:
        with pytest.raises(ProvisionError, match="no heartbeat signed with the new key"):
            provision(f"udpout:127.0.0.1:{vehicle.port}", mavsign.new_key(), timeout=2.0)
        assert "SETUP_SIGNING" in vehicle.received
    finally:
        vehicle.close()
