"""The agent's sample ring: the last samples in order, as a bounded deque keeps them."""

from __future__ import annotations

from collections import deque

import numpy as np

from swarm_bridge.agent.stats import AgentStats, Samples


def test_the_ring_holds_what_a_bounded_deque_holds() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        size = int(rng.integers(1, 40))
        ring, reference = Samples(size), deque(maxlen=size)
        for _ in range(int(rng.integers(0, 25))):
            if rng.random() < 0.5:
                value = float(rng.random())
                ring.append(value)
                reference.append(value)
            else:
                values = rng.random(int(rng.integers(0, 3 * size)))
                ring.extend(values)
                reference.extend(values.tolist())
            assert len(ring) == len(reference)
            assert ring.array().tolist() == list(reference) == list(ring)


def test_percentiles_of_the_samples() -> None:
    stats = AgentStats()
    assert stats.percentile("neighbour_ages", 50) is None
    stats.neighbour_ages.extend(np.array([0.1, 0.2, 0.3]))
    stats.lateness.append(0.5)
    assert stats.percentile("neighbour_ages", 50) == 0.2
    assert stats.summary()["lateness_p99"] == 0.5
