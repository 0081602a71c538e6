"""Link protocol details against a scripted peer: retries with ``confirmation``, timeouts,
IN_PROGRESS, acks meant for someone else, GCS heartbeats ignored, mode tables."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link import CommandTimeout, MavlinkLink, modes
from swarm_bridge.link.interface import AutopilotLink
from vehicle_sim.testing import free_udp_ports

pytestmark = pytest.mark.protocol


class ScriptedPeer:
    """A UDP MAVLink endpoint that answers COMMAND_LONG with ``answer(msg) -> [acks]``."""

    def __init__(self, answer: Callable[[Any], list[tuple[int, int]]], sysid: int = 1,
                 autopilot: int = 3) -> None:
        self.port = free_udp_ports(1)
        self.answer = answer
        self.seen: list[Any] = []
        self.sysid = sysid
        self.autopilot = autopilot
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}",
                                               source_system=sysid, source_component=1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = 0.0
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if time.monotonic() - last > 0.2 and self.conn.clients:
                last = time.monotonic()
                # a GCS heartbeat from another system first: the link must ignore it
                self.conn.mav.srcSystem = 200
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, 0)
                self.conn.mav.srcSystem = self.sysid
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, self.autopilot,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
            if msg is not None and msg.get_type() == "COMMAND_LONG":
                self.seen.append(msg)
                for result, target in self.answer(msg):
                    self.conn.mav.command_ack_send(msg.command, result, 0, 0, target, 191)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.conn.close()


@pytest.fixture
def peer_factory() -> Iterator[Callable[..., ScriptedPeer]]:
    peers: list[ScriptedPeer] = []

    def make(answer: Callable[[Any], list[tuple[int, int]]], **kw: Any) -> ScriptedPeer:
        peers.append(ScriptedPeer(answer, **kw))
        return peers[-1]

    yield make
    for p in peers:
        p.close()


def _link(peer: ScriptedPeer, **kw: Any) -> MavlinkLink:
    link = MavlinkLink(f"udpout:127.0.0.1:{peer.port}", command_timeout=0.2, **kw)
    assert link.wait_heartbeat(5.0) == peer.sysid
    return link


def test_gcs_heartbeat_is_ignored_and_autopilot_locked(peer_factory: Any) -> None:
    link = _link(peer_factory(lambda m: []))
    try:
        assert link.sysid == 1 and link.flavour == "ardupilot" and link.mode == "GUIDED"
        assert link.stats.foreign >= 1  # the GCS heartbeat of system 200
        assert isinstance(link, AutopilotLink)  # what the agent is given
    finally:
        link.close()


def test_retry_increments_confirmation_and_succeeds(peer_factory: Any) -> None:
    # ignore the first attempt, accept the retry
    peer = peer_factory(lambda m: [] if m.confirmation == 0 else [(0, 0)])
    link = _link(peer)
    try:
        assert link.wait(link.arm()) == mavlink.MAV_RESULT_ACCEPTED
        assert [m.confirmation for m in peer.seen] == [0, 1]
    finally:
        link.close()


def test_no_ack_times_out_after_every_retry(peer_factory: Any) -> None:
    peer = peer_factory(lambda m: [])
    link = _link(peer, command_retries=2)
    try:
        with pytest.raises(CommandTimeout, match=r"MAV_CMD_COMPONENT_ARM_DISARM: no "
                                                 r"COMMAND_ACK from vehicle 1 after 3"):
            link.wait(link.arm())
        assert len(peer.seen) == 3
    finally:
        link.close()


def test_in_progress_then_accepted_and_foreign_acks_ignored(peer_factory: Any) -> None:
    def answer(msg: Any) -> list[tuple[int, int]]:
        # an ack for another system, then IN_PROGRESS, then the final ACCEPTED
        return [(mavlink.MAV_RESULT_DENIED, 77), (mavlink.MAV_RESULT_IN_PROGRESS, 0),
                (mavlink.MAV_RESULT_ACCEPTED, 0)]

    link = _link(peer_factory(answer))
    try:
        assert link.wait(link.takeoff(5.0)) == mavlink.MAV_RESULT_ACCEPTED
    finally:
        link.close()


def test_same_command_is_serialised(peer_factory: Any) -> None:
    peer = peer_factory(lambda m: [(0, 0)])
    link = _link(peer)
    try:
        first = link.request_interval(33, 50.0)
        second = link.request_interval(30, 10.0)
        link.wait(second)
        assert first.ok and second.ok
        assert [int(m.param1) for m in peer.seen] == [33, 30]
    finally:
        link.close()


def test_mode_tables() -> None:
    assert modes.set_mode_params(modes.ARDUPILOT, "guided") == (1.0, 4.0, 0.0)
    assert modes.set_mode_params(modes.PX4, "OFFBOARD") == (1.0, 6.0, 0.0)
    assert modes.set_mode_params(modes.PX4, "LOITER") == (1.0, 4.0, 3.0)
    assert modes.mode_name(modes.PX4, 393216) == "OFFBOARD"
    assert modes.mode_name(modes.PX4, modes.px4_custom_mode(4, 3)) == "HOLD"
    assert modes.mode_name(modes.ARDUPILOT, 17) == "BRAKE"
    assert modes.is_control_mode(modes.PX4, 393216)
    assert not modes.is_control_mode(modes.ARDUPILOT, 5)
    with pytest.raises(ValueError, match="no mode"):
        modes.set_mode_params(modes.PX4, "GUIDED")
