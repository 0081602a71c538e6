"""Cell keys over Zenoh (loopback router, as in a SITL run): two groups 1 km apart each
receive only their own group's states while membership and a monitor's bus see everyone,
and a vehicle crossing cell borders never drops out of its neighbour's table."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import zenoh
from share_util import connect_config, free_port, record, wait_until

from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.cells import CellGrid
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol
SWARM = "cells"
GRID = CellGrid(side=80.0, reach=80.0, hysteresis=10.0)


@pytest.fixture
def sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session, zenoh.Session]]:
    """A router session (the monitor's) and two client sessions (two workers)."""
    port = free_port()
    router = open_session(ZenohConfig(mode="router", listen=(f"tcp/127.0.0.1:{port}",)))
    clients: list[zenoh.Session] = []
    try:
        for _ in range(2):
            clients.append(open_session(connect_config(port, mode="client")))
        yield router, clients[0], clients[1]
    finally:
        for session in clients:
            session.close()
        router.close()


def latest_seq(bus: SwarmBus, sysid: int) -> int | None:
    got = bus.state(sysid)
    return None if got is None else got.record.seq


def test_groups_far_apart_receive_only_their_own_states(sessions) -> None:
    router, a, b = sessions
    groups = {1: (0.0, 0.0), 2: (15.0, 5.0), 3: (30.0, -10.0),
              4: (1000.0, 0.0), 5: (1012.0, 8.0), 6: (1025.0, -3.0)}
    with SwarmBus(router, SWARM) as monitor, SwarmBus(a, SWARM, cells=GRID) as west, \
            SwarmBus(b, SWARM, cells=GRID) as east:
        members = {s: (west if s <= 3 else east).member(s) for s in groups}
        wait_until(lambda: all(bus.members() == set(groups) for bus in (monitor, west, east)),
                   10.0)
        for s, (x, y) in groups.items():  # the first state declares the cell subscriptions
            members[s].publish(record(sysid=s, seq=0, position=(x, y, 10.0)))
        for seq in range(1, 40):
            for s, (x, y) in groups.items():
                members[s].publish(record(sysid=s, seq=seq, position=(x, y, 10.0)))
            if seq > 5 and all(latest_seq(bus, s) == seq for bus, group in
                               ((west, (1, 2, 3)), (east, (4, 5, 6))) for s in group):
                break
        last = seq
        wait_until(lambda: all(latest_seq(monitor, s) == last for s in groups), 10.0)
        wait_until(lambda: all(latest_seq(west, s) == last for s in (1, 2, 3))
                   and all(latest_seq(east, s) == last for s in (4, 5, 6)), 10.0)
        assert set(monitor.latest()) == set(groups)           # the monitor sees everyone
        assert set(west.latest()) == {1, 2, 3}                # a worker its own group only
        assert set(east.latest()) == {4, 5, 6}
        assert west.members() == east.members() == set(groups)  # membership is everyone's
        assert west.stats.rejected == {} and east.stats.rejected == {}
        assert west.stats.received < monitor.stats.received


def test_a_vehicle_crossing_cell_borders_keeps_its_neighbour(sessions) -> None:
    """Sysid 2 flies east from x = 30 m past the border at 80 m (and its 10 m hysteresis)
    while sysid 1
    hovers at x = 60 m: each state of 2 published while it is within b of 1 reaches 1's
    bus (waited for, one by one), and 1's states reach 2's bus all along; far away, 2's
    states stop reaching 1's bus (its cells are no longer subscribed) but not the monitor."""
    router, a, b = sessions
    with SwarmBus(router, SWARM) as monitor, SwarmBus(a, SWARM, cells=GRID) as bus1, \
            SwarmBus(b, SWARM, cells=GRID) as bus2:
        hover, crosser = bus1.member(1), bus2.member(2)
        wait_until(lambda: bus1.members() == {1, 2} == bus2.members(), 10.0)
        seq = 0

        def publish_first() -> bool:  # until the first states' cell subscriptions are routed
            nonlocal seq
            seq += 1
            hover.publish(record(sysid=1, seq=seq, position=(60.0, 5.0, 10.0)))
            crosser.publish(record(sysid=2, seq=seq, position=(30.0, 0.0, 10.0)))
            # any state through (the one just published may still be on its way)
            return latest_seq(bus1, 2) is not None and latest_seq(bus2, 1) is not None

        wait_until(publish_first, 10.0, interval=0.05)
        cells = set()
        x = 30.0
        while x < 60.0 + GRID.reach - 2.0:
            seq += 1
            x += 2.0
            crosser.publish(record(sysid=2, seq=seq, position=(x, 0.0, 10.0)))
            hover.publish(record(sysid=1, seq=seq, position=(60.0, 5.0, 10.0)))
            cells.add(crosser.cell)
            wait_until(lambda s=seq: latest_seq(bus1, 2) == s and latest_seq(bus2, 1) == s,
                       10.0)
        assert cells == {(0, 0), (1, 0)}                      # it crossed at least one border
        assert bus1.stats.rejected == {} and bus2.stats.rejected == {}
        seen = latest_seq(bus1, 2)
        far = seq + 1

        def publish_far() -> bool:
            nonlocal far
            crosser.publish(record(sysid=2, seq=far, position=(1000.0, 0.0, 10.0)))
            far += 1  # a far state through (the one just published may still be on its way)
            return all((latest_seq(bus, 2) or 0) > seq for bus in (monitor, bus2))

        wait_until(publish_far, 10.0, interval=0.05)  # its own new cells, and the monitor
        assert crosser.cell == (12, 0)
        assert latest_seq(bus1, 2) == seen
