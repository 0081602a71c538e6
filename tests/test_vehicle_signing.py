"""MAVLink 2 signing in the simulated vehicles (issue 9 item 2): SETUP_SIGNING as each
autopilot does it, the unsigned messages each lets through, counted rejections, a signed
agent flying a signed vehicle, and the forged-timestamp jam that does not work.

Figures (printed with ``-s``): unsigned and forged commands rejected out of those sent.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import time
from typing import Any

import pytest
from agent_support import agent_config, drive, fleet
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import PEER, SYSID, Transport

import mavsign
from swarm_bridge.agent.agent import Agent, AgentPhase
from swarm_bridge.keys.provision import provision
from swarm_bridge.link import CommandTimeout, MavlinkLink
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session
from vehicle_sim.fleet import DEFAULT_HOME
from vehicle_sim.testing import free_udp_ports
from vehicle_sim.vehicle import Vehicle

KEY = bytes.fromhex("c3" * 32)
OTHER = bytes.fromhex("3c" * 32)
N = 25


def _vehicle(flavour: str, key: bytes | None = None) -> Vehicle:
    v = Vehicle(SYSID, flavour, DEFAULT_HOME, signing_key=key)
    v.set_param("SIM_BOOT_TIME", 0.0)
    v.attach(Transport(), [])
    return v


def _sender(key: bytes | None, sysid: int = 255, timestamp: int | None = None
            ) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = (mavsign.signing_timestamp(time.time()) if timestamp is None
                                 else timestamp)
    return mav


def _setup(mav: mavlink.MAVLink, key: bytes, ts: int | None = None) -> bytes:
    ts = mavsign.signing_timestamp(time.time()) if ts is None else ts
    return bytes(mav.setup_signing_encode(SYSID, 1, list(key), ts).pack(mav))


def _arm(mav: mavlink.MAVLink, target: int = SYSID) -> bytes:
    return bytes(mav.command_long_encode(target, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                         1, 0, 0, 0, 0, 0, 0).pack(mav))


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_setup_signing_turns_signing_on_then_needs_the_key(flavour):
    v = _vehicle(flavour)
    v.on_datagram(_setup(_sender(None), KEY), PEER)
    assert v.signing.enabled and v.signing.key == KEY and v.stats.setup_signing_accepted == 1
    v.on_datagram(_setup(_sender(None), OTHER), PEER)   # unsigned: dropped now
    assert v.signing.key == KEY and v.stats.rx_unsigned_rejected == 1
    v.on_datagram(_setup(_sender(OTHER), OTHER), PEER)  # signed with a wrong key
    assert v.signing.key == KEY and v.stats.rx_bad_signature == 1
    v.on_datagram(_setup(_sender(KEY), OTHER), PEER)    # signed with the current key
    assert v.signing.key == OTHER
    v.on_datagram(_setup(_sender(OTHER), bytes(32), 0), PEER)   # blank key: signing off
    assert not v.signing.enabled
    parser = mavlink.MAVLink(None)
    frames = v.endpoint.transport.sent
    assert any(f[0] == mavlink.PROTOCOL_MARKER_V2 and f[2] & mavlink.MAVLINK_IFLAG_SIGNED
               for f in frames)   # the vehicle signed while it had a key
    assert parser.parse_buffer(frames[-1])


def test_px4_refuses_setup_signing_while_armed_ardupilot_does_not():
    px4, ap = _vehicle("px4"), _vehicle("ardupilot")
    for v in (px4, ap):
        v.arm()
        v.on_datagram(_setup(_sender(None), KEY), PEER)
    assert not px4.signing.enabled and px4.stats.setup_signing_refused == 1
    assert ap.signing.enabled and ap.stats.setup_signing_accepted == 1


@pytest.mark.parametrize(("flavour", "passes", "blocked"), [
    ("ardupilot", ["RADIO_STATUS", "RADIO"], ["HEARTBEAT", "COMMAND_LONG"]),
    ("px4", ["HEARTBEAT", "RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"],
     ["RADIO", "COMMAND_LONG"]),
])
def test_unsigned_messages_each_autopilot_lets_through(flavour, passes, blocked):
    v = _vehicle(flavour, KEY)
    mav = _sender(None)
    samples = {
        "HEARTBEAT": mav.heartbeat_encode(6, 8, 0, 0, 4),
        "RADIO_STATUS": mav.radio_status_encode(200, 180, 50, 10, 10, 0, 0),
        "RADIO": mav.radio_encode(200, 180, 50, 10, 10, 0, 0),
        "ADSB_VEHICLE": mav.adsb_vehicle_encode(1, 0, 0, 0, 0, 0, 0, 0, b"X", 0, 0, 0, 0),
        "COLLISION": mav.collision_encode(0, 1, 0, 0, 0, 0, 0),
        "COMMAND_LONG": mav.command_long_encode(SYSID, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
    }
    for name in passes + blocked:
        v.on_datagram(bytes(samples[name].pack(mav)), PEER)
    assert v.stats.rx_unsigned_accepted == len(passes)
    assert v.stats.rx_unsigned_rejected == len(blocked)
    assert set(v.stats.by_type) == set(passes)
    assert not v.armed


def test_signing_key_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "v.key"
    bad.write_text("00\n")
    proc = subprocess.run([sys.executable, "-m", "vehicle_sim", "--count", "1", "--base-port",
                           "15000", "--signing-key", str(bad), "--duration", "1"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2 and str(bad) in proc.stderr


@pytest.mark.protocol
@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_unsigned_and_forged_commands_are_rejected_and_counted(tmp_path, flavour):
    """An attacker without the key: unsigned, wrong-key and tampered ARM commands, over UDP
    to a vehicle-sim process with --signing-key; the counts come from its --stats."""
    key_file, stats = tmp_path / "mavlink-{sysid}.key", tmp_path / "stats.json"
    mavsign.write_key(tmp_path / "mavlink-1.key", KEY)
    port = free_udp_ports(1)
    proc = subprocess.Popen([sys.executable, "-m", "vehicle_sim", "--count", "1",
                             "--base-port", str(port), "--flavour", flavour, "--signing-key",
                             str(key_file), "--stats", str(stats), "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.settimeout(0.2)
    try:
        assert proc.stdout is not None
        assert "vehicle-sim ready" in proc.stdout.readline()
        unsigned, wrong = _sender(None), _sender(OTHER)
        tampered_src = _sender(KEY)
        for _ in range(N):
            attacker.sendto(_arm(unsigned, 1), ("127.0.0.1", port))
        for mav in (wrong, tampered_src):
            for _ in range(N):
                frame = bytearray(_arm(mav, 1))
                if mav is tampered_src:
                    frame[-1] ^= 0x55   # right key, signature altered: forged
                attacker.sendto(bytes(frame), ("127.0.0.1", port))
        replies: list[Any] = []
        parser = mavlink.MAVLink(None)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            try:
                data, _ = attacker.recvfrom(4096)
            except TimeoutError:
                continue
            replies += parser.parse_buffer(data) or []
        assert not [m for m in replies if m.get_type() == "COMMAND_ACK"]
        proc.terminate()
        proc.communicate(timeout=20)
        counts = json.loads(stats.read_text())
        assert counts["rx_unsigned_rejected"] == N
        assert counts["rx_bad_signature"] == 2 * N
        assert counts["rx_messages"] == 0   # nothing reached a handler
        print(f"\n{flavour}: unsigned commands rejected {counts['rx_unsigned_rejected']} of "
              f"{N}, forged {counts['rx_bad_signature']} of {2 * N}")
    finally:
        attacker.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.protocol
@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_signed_agent_flies_a_signed_vehicle(tmp_path, flavour):
    key = tmp_path / "mavlink-1.key"
    mavsign.write_key(key, KEY)
    config = agent_config(**{"mavlink.signing_key": str(key), "swarm.altitude": 5.0,
                             "agent.start": "command"})
    with fleet(flavour, signing_key=str(key)) as sim, \
            open_session(agent_config().zenoh) as session, SwarmBus(session, "default") as bus:
        agent = Agent.connect(config, f"udpout:127.0.0.1:{sim.port(0)}", bus)
        try:
            drive([agent], lambda: agent.phase is AgentPhase.READY, 60.0, "airborne, signed")
            v = sim.vehicles[0]
            assert v.armed and v.altitude > 3.0
            assert v.stats.rx_bad_signature == 0 and v.stats.rx_unsigned_rejected == 0
            assert agent.link.stats.signature_rejected == 0
            assert (0, 1, 191) in v.signing.state.stream_timestamps   # the agent's stream
        finally:
            agent.shutdown()
    assert (tmp_path / "mavlink-1.key.timestamp").read_text().strip().isdigit()


def _forge_future(link: MavlinkLink) -> bytes:
    """A frame with the link's (sysid, compid, link id), a timestamp an hour ahead and a
    signature the attacker cannot compute."""
    mav = mavlink.MAVLink(None, srcSystem=link.master.mav.srcSystem,
                          srcComponent=link.master.mav.srcComponent)
    mav.signing.secret_key = OTHER
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link.master.mav.signing.link_id
    mav.signing.timestamp = link.master.mav.signing.timestamp + 3600 * 100_000
    frame = bytearray(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))
    assert struct.unpack("<IH", frame[-12:-6])   # a 48-bit timestamp in place
    return bytes(frame)


@pytest.mark.protocol
@pytest.mark.parametrize("guarded", [True, False])
def test_the_jam_does_not_work_on_our_vehicles(monkeypatch, guarded):
    """One forged future-timestamped frame with the agent's stream id; then the agent's
    genuine commands: answered with the guard, all lost without it (pymavlink's check)."""
    if not guarded:
        monkeypatch.setattr(mavsign, "install_guard", lambda mav: None)
    with fleet("ardupilot", signing_key=None) as sim:
        v = sim.vehicles[0]
        sim.call(lambda: v.signing.set_key(KEY, 0))
        link = MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", command_timeout=0.3,
                           command_retries=2, signing_key=KEY)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            link.wait_heartbeat(10.0)
            link.wait(link.set_mode("GUIDED"))
            attacker.sendto(_forge_future(link), ("127.0.0.1", sim.port(0)))
            time.sleep(0.3)
            if guarded:
                link.wait(link.set_mode("LOITER"))   # accepted: the stream still works
                assert sim.call(lambda: v.mode_name) == "LOITER"
            else:
                with pytest.raises(CommandTimeout):
                    link.wait(link.set_mode("LOITER"))
        finally:
            attacker.close()
            link.close()


@pytest.mark.protocol
def test_provision_a_simulated_vehicle():
    with fleet("ardupilot") as sim:
        new = mavsign.new_key()
        assert provision(f"udpout:127.0.0.1:{sim.port(0)}", new) == 1
        assert sim.vehicles[0].signing.key == new
        newer = mavsign.new_key()
        assert provision(f"udpout:127.0.0.1:{sim.port(0)}", newer, current=new) == 1
        assert sim.vehicles[0].signing.key == newer
