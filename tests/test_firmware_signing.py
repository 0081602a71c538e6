"""MAVLink 2 signing against the real firmware's own: ArduCopter SITL (the ``shared/``
build, or ``SWARM_BRIDGE_ARDUCOPTER``; skipped where absent).

One boot of one vehicle, in a fresh working directory (ArduCopter keeps the key in its
``eeprom.bin`` there), shared by the checks: ``swarm-bridge keys provision`` gives it a key
with SETUP_SIGNING; then, on SERIAL1, a MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION sent
unsigned, or signed with a wrong key, gets no answer while the vehicle's signed heartbeats
go on; the same command signed with the key is acknowledged and answered; and an agent
with the key file takes control (arms, takes off) over SERIAL1.
SERIAL1, not the agent's usual SERIAL0: ArduPilot accepts unsigned messages on channel 0
(``accept_unsigned_callback`` in GCS_Signing.cpp, "assumed to be secure channel").

PX4 runs the same checks where its binary has the signing code
(:func:`swarm_bridge.sitl.firmware.signing_missing_reason`: the ``MAV_SIGN_CFG`` parameter
or the key file name, PX4-Autopilot pull request #25284, first released in v1.17), booted
with ``MAV_SIGN_CFG`` 2 (signed messages only, on every link); the observer is its GCS
link. The shared v1.16.0 build has none of it, so those checks skip with that evidence,
and one check shows what v1.16 does instead: it ignores SETUP_SIGNING, so ``keys
provision`` fails and the vehicle's heartbeats stay unsigned.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from agent_support import agent_config, drive, free_tcp_port
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from share_util import subprocess_env, swarm_bridge_cmd

import mavsign
from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.config import ZenohConfig
from swarm_bridge.link import MavlinkLink
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.firmware import (
    ARDUCOPTER,
    PX4,
    FirmwareVehicle,
    Home,
    missing_reason,
    running_firmware,
    signing_missing_reason,
    start_firmware,
)

pytestmark = [pytest.mark.firmware, pytest.mark.protocol]

ORIGIN = (47.397742, 8.545594, 488.0)
ALT = 10.0  # m
KEY = bytes.fromhex("3c" * 32)
WRONG_KEY = bytes.fromhex("c3" * 32)
SIGNING_PARAMS = {ARDUCOPTER: {}, PX4: {"MAV_SIGN_CFG": 2.0}}
"""Boot parameters: PX4's MAV_SIGN_CFG 2 requires signatures on every link."""
SILENCE = 4.0  # s an ignored command is watched for an answer
ANSWERS = ("COMMAND_ACK", "AUTOPILOT_VERSION")


@dataclass
class SignedVehicle:
    """One firmware vehicle provisioned with ``KEY`` (its file at ``key_file``)."""

    vehicle: FirmwareVehicle
    key_file: Path


@pytest.fixture(scope="module", params=[ARDUCOPTER, PX4])
def signed(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
           ) -> Iterator[SignedVehicle]:
    """Boot one vehicle in a fresh folder and provision ``KEY`` with ``swarm-bridge keys``."""
    kind = request.param
    reason = missing_reason(kind) or signing_missing_reason(kind)
    if reason is not None:
        pytest.skip(reason)
    folder = tmp_path_factory.mktemp(f"signing-{kind}")
    key_file = folder / "mavlink-1.key"
    mavsign.write_key(key_file, KEY)
    fleet = start_firmware(kind, [Home(*ORIGIN)], folder, params=SIGNING_PARAMS[kind])
    try:
        vehicle = fleet.vehicles[0]
        done = _provision(vehicle, key_file)
        assert done.returncode == 0, done.stderr
        yield SignedVehicle(vehicle, key_file)
    finally:
        fleet.stop()


def _provision(vehicle: FirmwareVehicle, key_file: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        swarm_bridge_cmd("keys", "provision", "--mavlink", vehicle.connection,
                         "--key", str(key_file), "--timeout", "30"),
        env=subprocess_env(), capture_output=True, text=True, timeout=90)


def test_px4_without_signing_ignores_setup_signing(tmp_path: Path) -> None:
    """Where the PX4 binary has no signing code, SETUP_SIGNING changes nothing: provisioning
    fails, and the vehicle goes on sending unsigned heartbeats that anyone can read."""
    reason = missing_reason(PX4)
    if reason is not None:
        pytest.skip(reason)
    if signing_missing_reason(PX4) is None:
        pytest.skip("this PX4 signs: the signed checks cover it")
    key_file = tmp_path / "mavlink-1.key"
    mavsign.write_key(key_file, KEY)
    with running_firmware(PX4, [Home(*ORIGIN)], tmp_path,
                          params=SIGNING_PARAMS[PX4]) as fleet:
        vehicle = fleet.vehicles[0]
        done = _provision(vehicle, key_file)
        assert done.returncode != 0
        assert "not provisioned" in done.stderr
        master = mavutil.mavlink_connection(vehicle.connection, source_system=254)
        try:
            heartbeats = [master.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
                          for _ in range(3)]
        finally:
            master.close()
        assert all(hb is not None and not hb.get_signed() for hb in heartbeats)


def _observer(signed: SignedVehicle) -> MavlinkLink:
    """A link with ``KEY`` on SERIAL1: it reads only what the vehicle signs with the key."""
    link = MavlinkLink(signed.vehicle.observer, sysid=signed.vehicle.sysid,
                       signing_key=KEY, command_timeout=2.0, command_retries=1)
    link.wait_heartbeat(20.0)
    return link


def _request_version(link: MavlinkLink, key: bytes | None) -> None:
    """Send MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION) as ``link``'s own system and
    component, unsigned (``key`` None) or signed with ``key`` instead of the link's."""
    mav = mavlink.MAVLink(None, srcSystem=link.master.mav.srcSystem,
                          srcComponent=link.master.mav.srcComponent)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = max(mavsign.signing_timestamp(time.time()),
                                    link.master.mav.signing.timestamp + 1)  # no replay
    msg = mav.command_long_encode(
        link.target_system, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    link.master.write(msg.pack(mav))


def _assert_ignored(signed: SignedVehicle, key: bytes | None) -> None:
    link = _observer(signed)
    try:
        _request_version(link, key)
        heartbeat = link.last_heartbeat
        end = time.monotonic() + SILENCE
        while time.monotonic() < end:
            link.poll()
            time.sleep(0.01)
        answers = {kind: link.stats.counts.get(kind, 0) for kind in ANSWERS}
        assert answers == dict.fromkeys(ANSWERS, 0)
        assert link.last_heartbeat != heartbeat  # the vehicle went on talking, signed
    finally:
        link.close()


def test_unsigned_command_gets_no_answer(signed: SignedVehicle) -> None:
    _assert_ignored(signed, None)


def test_command_signed_with_a_wrong_key_gets_no_answer(signed: SignedVehicle) -> None:
    _assert_ignored(signed, WRONG_KEY)


def test_command_signed_with_the_key_is_answered(signed: SignedVehicle) -> None:
    link = _observer(signed)
    try:
        pending = link.command(mavlink.MAV_CMD_REQUEST_MESSAGE,
                               mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert link.wait(pending, 10.0) == mavlink.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 5.0
        while not link.stats.counts.get("AUTOPILOT_VERSION") and time.monotonic() < end:
            link.poll()
            time.sleep(0.01)
        assert link.stats.counts.get("AUTOPILOT_VERSION", 0) >= 1
        assert link.signing
    finally:
        link.close()


def test_agent_with_the_key_takes_control(signed: SignedVehicle) -> None:
    port = free_tcp_port()
    session = open_session(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    bus = SwarmBus(session, "firmware-signing")
    config = agent_config(**{"swarm.origin": list(ORIGIN), "swarm.altitude": ALT,
                             "agent.takeoff_timeout": 120.0,
                             "mavlink.signing_key": str(signed.key_file)})
    agents = [Agent.connect(config, signed.vehicle.observer, bus)]
    try:
        drive(agents, lambda: agents[0].phase is AgentPhase.READY, 180.0, "airborne")
        agent = agents[0]
        assert agent.link.signing and agent.link.armed and agent.link.in_control_mode
        assert abs(agent.position[2] - ALT) < 1.5  # ENU up, m
    finally:
        shutdown_agents(agents)
        bus.close()
        session.close()
