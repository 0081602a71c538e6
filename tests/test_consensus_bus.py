"""The agreed-centroid record on the bus, over real Zenoh sessions on 127.0.0.1: carried as
the attachment of the state put (with and without cells), stored beside the state, and an
older peer's state (no attachment) or a garbage attachment leaves the member out of the
consensus only, counted."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import zenoh
from share_util import connect_config, free_port, listen_config, record, wait_until

from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.cells import CellGrid
from swarm_bridge.share.codec import CentroidRecord, encode_centroid, encode_state
from swarm_bridge.share.keys import state_key
from swarm_bridge.share.neighbours import NeighbourTable
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol
SWARM = "consensus"


@pytest.fixture
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    port = free_port()
    a = open_session(listen_config(port, lease=1.0))
    try:
        b = open_session(connect_config(port, lease=1.0))
        try:
            yield a, b
        finally:
            b.close()
    finally:
        a.close()


@pytest.mark.parametrize("cells", [None, CellGrid(side=80.0, reach=80.0, hysteresis=10.0)])
def test_the_record_rides_with_its_state(pair, cells):
    a, b = pair
    with SwarmBus(a, SWARM, cells=cells) as sender, SwarmBus(b, SWARM, cells=cells) as bus:
        member, receiver = sender.member(3), bus.member(4)
        wait_until(lambda: 3 in bus.members(), 5.0)

        def delivered() -> bool:
            receiver.publish(record(sysid=4, seq=1))  # with cells: subscribes to its own
            member.publish(record(sysid=3, seq=8, position=(1.0, 2.0, 3.0)),
                           CentroidRecord(8, (4.0, -5.0, 0.5), 2.25))
            got = bus.state(3)
            return got is not None and got.centroid is not None

        wait_until(delivered, 10.0, interval=0.05)
        assert bus.state(3).centroid == CentroidRecord(8, (4.0, -5.0, 0.5), 2.25)
        assert bus.stats.centroids >= 1 and bus.stats.centroids_rejected == {}
        neighbours = NeighbourTable(4, 5.0, 0.0).select(bus.table(), bus.state(3).record.time, 3)
        assert list(neighbours.sysids) == [3]
        np.testing.assert_array_equal(neighbours.offsets, [[4.0, -5.0, 0.5]])
        np.testing.assert_array_equal(neighbours.degrees, [2.25])
        with pytest.raises(ValueError, match="seq"):
            member.publish(record(sysid=3, seq=9), CentroidRecord(8, (0.0, 0.0, 0.0), 1.0))


@pytest.mark.parametrize(("attachment", "reason"), [
    (None, None),                                                     # an older peer
    (b"\x01garbage", "length"),
    (b"\x02" + encode_centroid(CentroidRecord(5, (0.0, 0.0, 0.0), 1.0))[1:], "version"),
    (encode_centroid(CentroidRecord(4, (0.0, 0.0, 0.0), 1.0)), "seq"),
    (encode_centroid(CentroidRecord(5, (0.0, 0.0, 0.0), 1.0))[:29] + b"\xff" * 8, "non_finite"),
])
def test_a_state_without_a_valid_record_is_kept_and_the_refusal_counted(pair, attachment,
                                                                        reason):
    a, b = pair
    with SwarmBus(b, SWARM) as bus:
        bus.member(4)
        token = a.liveliness().declare_token(f"swarm/{SWARM}/alive/3")
        try:
            wait_until(lambda: 3 in bus.members(), 5.0)
            key = state_key("swarm", SWARM, 3)

            def delivered() -> bool:
                a.put(key, encode_state(record(sysid=3, seq=5)), attachment=attachment)
                return bus.state(3) is not None

            wait_until(delivered, 10.0, interval=0.05)
            got = bus.state(3)
            assert got.record.seq == 5 and got.centroid is None
            stats = bus.stats
            assert stats.rejected == {} and stats.centroids == 0
            if reason is None:
                assert stats.centroids_rejected == {}
            else:
                assert set(stats.centroids_rejected) == {reason}
            neighbours = NeighbourTable(4, 5.0, 0.0).select(bus.table(), got.record.time, 2)
            assert list(neighbours.sysids) == [3] and list(neighbours.degrees) == [-1.0]
        finally:
            token.undeclare()
