"""The setpoints a udpout MavlinkLink sends are, byte for byte, pymavlink's packing of the
same SET_POSITION_TARGET_LOCAL_NED (sequence numbers and signing included), and a
non-finite setpoint is refused before anything is sent."""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link import MavlinkLink
from swarm_bridge.link.session import (
    ACCEL_TYPE_MASK,
    COMPANION_COMPONENT,
    MAV_FRAME_LOCAL_NED,
    VELOCITY_TYPE_MASK,
)

KEY = bytes(range(32))
WALL = 1.7e9  # s, UNIX: a fixed wall clock for the signing timestamps
SYSID = 7


class _Sink:
    def write(self, data: bytes) -> None:
        pass


@pytest.fixture(scope="module")
def vehicle() -> Iterator[socket.socket]:
    """The socket the links send to (a vehicle's UDP port, nobody answering)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    yield sock
    sock.close()


def _link(port: int, signed: bool) -> MavlinkLink:
    link = MavlinkLink(f"udpout:127.0.0.1:{port}", sysid=SYSID, clock=lambda: 0.0,
                       wall=lambda: WALL, signing_key=KEY if signed else None)
    link.target_system = SYSID
    return link


def _received(vehicle: socket.socket) -> list[bytes]:
    """The datagrams waiting at ``vehicle`` (the link's first HEARTBEAT among them)."""
    out = []
    vehicle.setblocking(False)
    try:
        while True:
            out.append(vehicle.recv(1024))
    except BlockingIOError:
        pass
    finally:
        vehicle.settimeout(5.0)
    return out


def _expected(link: MavlinkLink, seq: int, timestamp: int, type_mask: int,
              v: tuple[float, float, float], a: tuple[float, float, float]) -> bytes:
    """pymavlink's frame of the setpoint (time_boot_ms 0: the link's clock stands still),
    packed by an encoder in the link's state before the send."""
    sent = link.master.mav
    mav = mavlink.MAVLink(_Sink(), srcSystem=sent.srcSystem, srcComponent=COMPANION_COMPONENT)
    mav.seq = seq
    if sent.signing.sign_outgoing:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = sent.signing.link_id
        mav.signing.timestamp = timestamp
    msg = mavlink.MAVLink_set_position_target_local_ned_message(
        0, SYSID, 1, MAV_FRAME_LOCAL_NED, type_mask, 0.0, 0.0, 0.0, *v, *a, 0.0, 0.0)
    return bytes(msg.pack(mav))


_float = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(signed=st.booleans(), seq=st.integers(0, 255), velocity=st.booleans(),
       vector=st.tuples(_float, _float, _float))
def test_setpoints_are_pymavlinks_frames(vehicle: socket.socket, signed: bool, seq: int,
                                         velocity: bool,
                                         vector: tuple[float, float, float]) -> None:
    link = _link(vehicle.getsockname()[1], signed)
    try:
        _received(vehicle)
        mav = link.master.mav
        mav.seq = seq
        timestamp = mav.signing.timestamp
        zero = (0.0, 0.0, 0.0)
        if velocity:
            link.send_velocity_ned(np.array(vector))
            want = _expected(link, seq, timestamp, VELOCITY_TYPE_MASK, vector, zero)
        else:  # as an array or, as the agent's setpoint form sends it, three floats
            link.send_accel_ned(np.array(vector) if seq % 2 else vector)
            want = _expected(link, seq, timestamp, ACCEL_TYPE_MASK, zero, vector)
        assert _received(vehicle) == [want]
        assert mav.seq == (seq + 1) % 256
        assert link.stats.sent_setpoints == 1
        if signed:
            assert mav.signing.timestamp == timestamp + 1
    finally:
        link.close()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_setpoint_is_refused_and_nothing_sent(vehicle: socket.socket,
                                                           bad: float) -> None:
    link = _link(vehicle.getsockname()[1], signed=False)
    try:
        _received(vehicle)
        seq = link.master.mav.seq
        for send in (link.send_accel_ned, link.send_velocity_ned):
            with pytest.raises(ValueError, match="non-finite"):
                send(np.array([0.5, bad, 0.0]))
        with pytest.raises(ValueError, match="non-finite"):
            link.send_accel_ned((0.5, 0.0, bad))  # three floats, as the agent's form sends
        assert _received(vehicle) == []
        assert link.master.mav.seq == seq
        assert link.stats.sent_setpoints == 0
    finally:
        link.close()
