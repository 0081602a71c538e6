"""The consensus steps of a batch of agents in one call: each agent's own step."""

from __future__ import annotations

import numpy as np
import pytest
from fake_bus import FakeBus
from hypothesis import given, settings
from hypothesis import strategies as st
from law_support import config_law
from test_agent_unit import ALT
from test_consensus_agent import navigating, neighbour

from swarm_bridge.agent.batch import LawBatch, padded_states
from swarm_bridge.config import load_config
from swarm_bridge.flock.centroid import agent_consensus_step, agents_consensus_step
from swarm_bridge.share.codec import CentroidRecord


@settings(deadline=None, max_examples=80)
@given(counts=st.lists(st.integers(0, 15), min_size=1, max_size=8),
       seed=st.integers(0, 2**16), dim=st.sampled_from([2, 3]),
       leak=st.sampled_from([0.0, 0.05, 1.0]))
def test_the_batched_step_is_each_agents_own(counts, seed, dim, leak) -> None:
    rng = np.random.default_rng(seed)
    law = config_law(load_config(None, {"flock.strategy": "spaced", "swarm.dim": dim,
                                        "flock.destination": [60.0, 0.0, 20.0][:dim]}))
    m = len(counts)
    own = np.hstack([rng.uniform(-50.0, 50.0, (m, dim)), rng.normal(0.0, 1.0, (m, dim))])
    others = [np.hstack([rng.uniform(-100.0, 100.0, (q, dim)), rng.normal(0.0, 1.0, (q, dim))])
              for q in counts]
    valid = [rng.random(q) < 0.7 for q in counts]
    offset = rng.normal(0.0, 10.0, (m, dim))
    others_offset = [rng.normal(0.0, 10.0, (q, dim)) for q in counts]
    others_degree = [np.where(v, rng.uniform(0.0, 20.0, q), -1.0) for v, q in
                     zip(valid, counts, strict=True)]
    dt = rng.uniform(0.05, 0.3, m)
    published = rng.uniform(0.0, 20.0, m)
    _, slots_states, slots = padded_states(list(own), others)
    q = slots.shape[1]
    seen = np.zeros((m, q), dtype=bool)
    offsets, degrees = np.zeros((m, q, dim)), np.zeros((m, q))
    for k, count in enumerate(counts):
        seen[k, :count], offsets[k, :count] = valid[k], others_offset[k]
        degrees[k, :count] = others_degree[k]
    mixed, degree = agents_consensus_step(law, own, slots_states, seen, offset, offsets,
                                          degrees, dt, published, leak)
    assert mixed.shape == (m, dim) and degree.shape == (m,)
    for k in range(m):
        alone, alone_degree = agent_consensus_step(
            law, own[k], others[k], valid[k], offset[k], others_offset[k], others_degree[k],
            float(dt[k]), float(published[k]), leak)
        np.testing.assert_allclose(degree[k], alone_degree, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(mixed[k], alone, rtol=1e-12, atol=1e-9)
        if alone_degree == 0.0:
            np.testing.assert_array_equal(mixed[k], offset[k])


def test_agents_stepped_in_one_batch_fly_as_each_alone() -> None:
    """Three navigating agents stepped together (one selection, one consensus step, one
    law call) keep the offsets and send the setpoints of three twins stepped alone."""
    # the flights' clocks lag the wall clock on a loaded machine: no brake for a late batch
    patient = {"agent.max_lateness": 1.0e6}
    batched = [navigating(**patient) for _ in range(3)]
    alone = [navigating(**patient) for _ in range(3)]
    shared = FakeBus()
    for flight in batched:
        flight.agent.bus = flight.agent.neighbourhood.bus = shared  # type: ignore[union-attr]
    try:
        for tick in range(4):
            for k, (one, twin) in enumerate(zip(batched, alone, strict=True)):
                for flight, bus in ((one, shared), (twin, twin.bus)):
                    flight.bus = bus
                    neighbour(flight, 7, (20.0, 0.0, ALT), CentroidRecord(1, (1.0, 0.0, 0.0), 1.0))
                    neighbour(flight, 8, (0.0, 14.0 + tick, ALT),
                              CentroidRecord(1, (0.0, -2.0, 0.0), 2.0))
                    neighbour(flight, 9, (-9.0, 3.0, ALT), None)
                    flight.fix((3.0 * k, -2.0 * k, ALT), (0.5, 0.0, 0.0))
            batch = LawBatch()
            for flight in batched:
                flight.t += flight.agent.period
                flight.agent.step(flight.t, batch=batch)
            batch.run()
            for twin in alone:
                twin.step()
        for one, twin in zip(batched, alone, strict=True):
            a, b = one.agent.controller, twin.agent.controller
            assert b.degree > 0.0
            np.testing.assert_allclose(a.offset, b.offset, rtol=1e-12, atol=1e-12)
            assert a.degree == pytest.approx(b.degree, rel=1e-12)
            assert len(one.sent) == len(twin.sent) == 4
            np.testing.assert_allclose(one.sent, twin.sent, rtol=1e-9, atol=1e-9)
    finally:
        for flight in batched + alone:
            flight.agent.shutdown()
