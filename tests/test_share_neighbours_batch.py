"""Bulk operations on the neighbour table: select_many gives each agent exactly its own
select's neighbours, put_many writes what a put per sample writes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import CentroidRecord, Flavour, StateRecord, StatusFlags
from swarm_bridge.share.neighbours import NeighbourTable, StateTable, select_many

NOW = 1.8e9

finite = st.floats(-1.0e3, 1.0e3, allow_nan=False)
odd = st.one_of(finite, st.sampled_from([float("nan"), float("inf"), -float("inf")]))
member = st.tuples(st.integers(1, 255), st.floats(-0.5, 3.0), st.tuples(odd, odd, odd),
                   st.tuples(finite, finite, finite), st.booleans(), finite)
agent = st.tuples(st.integers(1, 255), st.floats(-0.2, 0.5), st.floats(0.05, 2.0),
                  st.one_of(st.just(0.5), st.floats(0.0, 1.0)))  # often one limit for all


def _table(members: list, dropped: list[int]) -> StateTable:
    table = StateTable.empty()
    for sysid, age, position, velocity, with_record, degree in members:
        record = (CentroidRecord(0, (position[0], 1.0, -2.0), abs(degree) % 254.0)
                  if with_record else None)
        table.put(sysid, NOW - age, position, velocity, record)
    for sysid in dropped:
        table.drop(sysid)
    return table


@settings(deadline=None, max_examples=200)
@given(members=st.lists(member, max_size=40), dropped=st.lists(st.integers(1, 255), max_size=5),
       agents=st.lists(agent, min_size=1, max_size=20), dim=st.sampled_from([2, 3]))
def test_the_batched_selection_is_each_agents_own(members, dropped, agents, dim) -> None:
    table = _table(members, dropped)
    selectors = [NeighbourTable(own, max_age, extrapolation)
                 for own, _, max_age, extrapolation in agents]
    nows = [NOW + later for _, later, _, _ in agents]
    batched = select_many(table, selectors, nows, dim)
    assert len(batched) == len(agents)
    for selector, now, got in zip(selectors, nows, batched, strict=True):
        alone = selector.select(table, now, dim)
        assert got.sysids.dtype == alone.sysids.dtype
        for name in ("sysids", "states", "ages", "offsets", "degrees"):
            mine, theirs = getattr(got, name), getattr(alone, name)
            assert mine.shape == theirs.shape, name
            np.testing.assert_array_equal(mine, theirs, err_msg=name)  # bit for bit, NaN too
        if len(got):
            np.testing.assert_array_equal(got.youngest, alone.ages.min())
        else:
            assert got.youngest is None
        if got.finite:
            assert np.isfinite(alone.states).all()
    finite_states = [np.isfinite(s.states).all() for s in batched]
    if all(finite_states) and all(abs(s.states).max(initial=0.0) < 1.0e6 for s in batched):
        assert all(s.finite for s in batched)  # (no sum that overflows)


def test_no_agents_and_a_wrong_dimension() -> None:
    assert select_many(StateTable.empty(), [], [], 2) == []
    with pytest.raises(ValueError, match="dim"):
        select_many(StateTable.empty(), [NeighbourTable(1, 1.0, 0.5)], [NOW], 4)
    with pytest.raises(ValueError, match="decision instants"):
        select_many(StateTable.empty(), [NeighbourTable(1, 1.0, 0.5)], [], 2)


received = st.tuples(st.integers(1, 255), st.floats(0.0, 3.0), st.tuples(odd, odd, odd),
                     st.tuples(finite, finite, finite), st.booleans(), finite)


@settings(deadline=None, max_examples=100)
@given(before=st.lists(member, max_size=10), samples=st.lists(received, max_size=30))
def test_a_bulk_write_is_the_samples_written_one_by_one(before, samples) -> None:
    """StateTable.put_many (the bus's drain) leaves the table as a put per sample."""
    one_by_one, bulk = _table(before, []), _table(before, [])
    latest: dict[int, Received] = {}
    for sysid, age, position, velocity, with_record, degree in samples:
        centroid = CentroidRecord(0, (1.0, position[1], 0.0), abs(degree) % 254.0) \
            if with_record else None
        record = StateRecord(sysid, 0, NOW - age, position, velocity, StatusFlags(0),
                             Flavour.PX4, "OFFBOARD")
        one_by_one.put(sysid, record.time, position, velocity, centroid)
        latest[sysid] = Received(record, NOW, centroid)
    bulk.put_many(latest)
    for name in ("present", "time", "state", "centroid"):
        np.testing.assert_array_equal(getattr(bulk, name), getattr(one_by_one, name), name)
    assert bulk.oldest() == one_by_one.oldest()
