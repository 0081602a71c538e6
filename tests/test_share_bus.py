"""SwarmBus over real Zenoh sessions on 127.0.0.1 (multicast scouting off)."""

from __future__ import annotations

import math
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from share_util import connect_config, free_port, listen_config, record, wait_until

from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import encode_state
from swarm_bridge.share.keys import state_key
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol
SWARM = "test"
PEER = Path(__file__).with_name("share_peer_proc.py")


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session, int]]:
    """Two peer sessions: ``a`` listens on a free port, ``b`` connects to it."""
    port = free_port()
    a = open_session(listen_config(port, lease=1.0))
    try:
        b = open_session(connect_config(port, lease=1.0))
        try:
            yield a, b, port
        finally:
            b.close()
    finally:
        a.close()


def test_two_buses_exchange_states(pair):
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a, SwarmBus(b, SWARM) as bus_b:
        m1, m2 = bus_a.member(1), bus_b.member(2)
        wait_until(lambda: bus_a.members() == {1, 2} == bus_b.members(), 5.0)
        for seq in range(3):
            m1.publish(record(sysid=1, seq=seq, position=(1.0, 2.0, 3.0)))
            m2.publish(record(sysid=2, seq=seq, mode="OFFBOARD"))
        wait_until(lambda: all(len(bus.latest()) == 2 and bus.latest()[1].record.seq == 2
                               and bus.latest()[2].record.seq == 2 for bus in (bus_a, bus_b)), 5.0)
        got = bus_b.latest()
        assert got[1].record.position == (1.0, 2.0, 3.0)
        assert got[2].record.mode == "OFFBOARD"   # own state comes back through the session
        assert got[1].received >= got[1].record.time
        assert bus_b.stats.accepted == 6 and bus_b.stats.rejected == {}
        with pytest.raises(ValueError):
            m1.publish(record(sysid=2))
        with pytest.raises(ValueError):
            bus_a.member(1)


def test_a_state_read_without_draining_sees_what_the_last_read_stored(pair):
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a, SwarmBus(b, SWARM) as bus_b:
        m1 = bus_a.member(1)
        wait_until(lambda: 1 in bus_b.members(), 5.0)
        m1.publish(record(sysid=1, seq=0))
        wait_until(lambda: bus_b.state(1) is not None, 5.0)
        m1.publish(record(sysid=1, seq=1))
        time.sleep(0.5)  # delivered into Zenoh's queue, not read
        assert bus_b.state(1, fresh=False).record.seq == 0
        wait_until(lambda: bus_b.state(1).record.seq == 1, 5.0)  # a read drains it
        assert bus_b.state(1, fresh=False).record.seq == 1


def test_history_reports_earlier_members(pair):
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a:
        member = bus_a.member(11)
        member.publish(record(sysid=11))
        time.sleep(0.2)
        with SwarmBus(b, SWARM) as late:
            wait_until(lambda: 11 in late.members(), 5.0)
            assert late.stats.joins == 1
            member.publish(record(sysid=11, seq=2))
            wait_until(lambda: 11 in late.latest(), 5.0)


def test_closed_member_leaves_the_other_bus(pair):
    """Its liveliness token goes with it: the other bus drops it and counts a leave (a
    latency figure is printed, not asserted: a loaded machine may take seconds)."""
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a, SwarmBus(b, SWARM) as bus_b:
        member = bus_a.member(5)
        wait_until(lambda: 5 in bus_b.members(), 5.0)  # linked: the state is not lost
        member.publish(record(sysid=5))
        wait_until(lambda: 5 in bus_b.latest(), 5.0)
        start = time.monotonic()
        member.close()
        wait_until(lambda: 5 not in bus_b.latest(), 10.0)
        elapsed = time.monotonic() - start
        print(f"\nmember close -> gone from the other bus in {elapsed * 1000:.1f} ms")
        assert bus_b.stats.leaves == 1
        member.close()   # idempotent


def test_stale_and_restart(pair):
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a, SwarmBus(b, SWARM) as bus_b:
        member = bus_a.member(3)
        wait_until(lambda: 3 in bus_b.members(), 5.0)
        t = time.time()
        member.publish(record(sysid=3, seq=10, t=t))
        member.publish(record(sysid=3, seq=9, t=t - 0.05))     # reordered older sample
        member.publish(record(sysid=3, seq=10, t=t))           # a repeat
        wait_until(lambda: bus_b.stats.received == 3, 5.0)
        assert bus_b.latest()[3].record.seq == 10
        assert bus_b.stats.rejected == {"stale": 2}
        member.publish(record(sysid=3, seq=0, t=t + 0.5))      # publisher restarted: newer time
        wait_until(lambda: bus_b.latest()[3].record.seq == 0, 5.0)
        member.publish(record(sysid=3, seq=2**32 - 1, t=t + 0.4))  # serial-older, older time
        wait_until(lambda: bus_b.stats.received == 5, 5.0)
        assert bus_b.latest()[3].record.seq == 0
        assert bus_b.stats.rejected == {"stale": 3}
        member.publish(record(sysid=3, seq=2**32 - 1, t=t + 0.6))
        member.publish(record(sysid=3, seq=0, t=t + 0.6))      # seq wraps: 0 follows 2**32 - 1
        wait_until(lambda: bus_b.stats.received == 7, 5.0)
        assert bus_b.latest()[3].record.seq == 0
        assert bus_b.stats.rejected == {"stale": 3}


def test_garbage_is_counted_and_never_reaches_latest(pair):
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a, SwarmBus(b, SWARM) as bus_b:
        member = bus_a.member(4)
        wait_until(lambda: 4 in bus_b.members(), 5.0)
        good = bytearray(encode_state(record(sysid=4)))
        nan = bytearray(good)
        struct.pack_into("<d", nan, 17, math.nan)                # x
        fast = bytearray(good)
        struct.pack_into("<d", fast, 41, 7500.0)                 # vx, m/s
        key = state_key("swarm", SWARM, 4)
        garbage = {
            "length": [b"", b"hello", bytes(good[:-3])],
            "version": [b"\x07" + bytes(good[1:])],
            "sysid": [bytes(encode_state(record(sysid=5)))],
            "non_finite": [bytes(nan)],
            "implausible": [bytes(fast), encode_state(record(sysid=4, t=time.time() + 60))],
            "mode": [bytes(good[:65]) + b"\xff" * 8],
        }
        for payloads in garbage.values():
            for payload in payloads:
                a.put(key, payload)
        a.put(f"swarm/{SWARM}/state/four", bytes(good))
        total = sum(len(p) for p in garbage.values()) + 1
        wait_until(lambda: bus_b.stats.received == total, 5.0)
        stats = bus_b.stats
        assert stats.rejected == {**{k: len(v) for k, v in garbage.items()}, "key": 1}
        assert stats.accepted == 0
        assert bus_b.latest() == {}
        member.publish(record(sysid=4))
        wait_until(lambda: 4 in bus_b.latest(), 5.0)


def test_commands_are_delivered_once_with_cursors(pair):
    a, b, _ = pair
    with SwarmBus(a, SWARM) as bus_a, SwarmBus(b, SWARM) as bus_b:
        time.sleep(0.2)
        sent = bus_a.send_command("start", repeats=3, interval=0.01)
        goto = bus_a.send_command("goto", (40.0, -40.0))
        wait_until(lambda: bus_b.command_cursor() == 2, 5.0)
        time.sleep(0.1)
        cmds, cursor = bus_b.commands_since(0)
        assert cmds == [sent, goto] and cursor == 2
        assert bus_b.commands_since(cursor) == ([], 2)
        assert bus_b.commands_since(1) == ([goto], 2)
        assert bus_a.commands_since(0)[0] == [sent, goto]   # the sender's own bus too
        b.put(f"swarm/{SWARM}/command", b"\x01\x09")
        wait_until(lambda: bus_b.stats.commands_rejected == {"length": 1}, 5.0)
        assert bus_b.stats.commands == 2


def _spawn_peer(port: int, sysid: int, lease: float,
                mode: str = "peer") -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, str(PEER), str(port), str(sysid), str(lease),
                             SWARM, mode],
                            stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == "ready", line
    return proc


def _reap(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)
    if proc.stdout is not None:
        proc.stdout.close()


@pytest.mark.parametrize("how", ["sigkill", "sigstop"])
def test_dead_process_leaves(how):
    """SIGKILL closes the TCP link: Zenoh drops the token at once. SIGSTOP freezes the peer
    with its socket open: only the link lease (here 1 s) notices."""
    port = free_port()
    lease = 1.0
    with open_session(listen_config(port, lease=lease)) as session, \
            SwarmBus(session, SWARM) as bus:
        proc = _spawn_peer(port, 21, lease)
        try:
            wait_until(lambda: 21 in bus.latest(), 10.0)
            start = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL if how == "sigkill" else signal.SIGSTOP)
            elapsed = wait_until(lambda: 21 not in bus.latest(), 5.0 * lease + 5.0)
            elapsed = time.monotonic() - start
            print(f"\n{how}: member gone after {elapsed * 1000:.0f} ms (lease {lease} s)")
            if how == "sigkill":
                assert elapsed < 1.0
            else:
                assert elapsed > 0.5 * lease
        finally:
            _reap(proc)


def test_killed_client_leaves_through_a_router():
    """The SITL wiring: a router, agents' sessions as clients. The router sees the killed
    client's link close and withdraws its token from the other clients."""
    port = free_port()
    with open_session(listen_config(port, mode="router")), \
            open_session(connect_config(port, mode="client")) as session, \
            SwarmBus(session, SWARM) as bus:
        proc = _spawn_peer(port, 22, 10.0, mode="client")
        try:
            wait_until(lambda: 22 in bus.latest(), 10.0)
            start = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            wait_until(lambda: 22 not in bus.latest(), 5.0)
            elapsed = time.monotonic() - start
            print(f"\nsigkill via router: member gone after {elapsed * 1000:.0f} ms")
            assert elapsed < 1.0
        finally:
            _reap(proc)
