"""The neighbour table holds each member's centroid record beside its state: handed out
with the selected neighbours, cleared by a state without one and by a leave."""

from __future__ import annotations

import numpy as np

from swarm_bridge.share.codec import CentroidRecord
from swarm_bridge.share.neighbours import NeighbourTable, StateTable

NOW = 1.8e9


def test_records_ride_with_their_states() -> None:
    table = StateTable.empty()
    table.put(3, NOW, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), CentroidRecord(1, (4.0, 5.0, 6.0), 2.5))
    table.put(9, NOW, (7.0, 8.0, 9.0), (0.0, 0.0, 0.0))               # an older peer
    snapshot = table.copy()
    for dim, offsets in ((2, [[4.0, 5.0], [0.0, 0.0]]), (3, [[4.0, 5.0, 6.0], [0.0] * 3])):
        got = NeighbourTable(1, 1.0, 0.5).select(snapshot, NOW, dim)
        assert list(got.sysids) == [3, 9]
        np.testing.assert_array_equal(got.offsets, offsets)
        np.testing.assert_array_equal(got.degrees, [2.5, -1.0])
    table.put(3, NOW + 0.05, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0))       # next state, no record
    table.drop(9)
    later = NeighbourTable(1, 1.0, 0.5).select(table, NOW + 0.05, 2)
    assert list(later.sysids) == [3] and list(later.degrees) == [-1.0]
    assert list(NeighbourTable(1, 1.0, 0.5).select(snapshot, NOW, 2).degrees) == [2.5, -1.0]
