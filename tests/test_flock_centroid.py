"""Agreed centroid estimates (``spaced.consensus_rate``): the consensus and what it does to
navigation of a lattice wider than the sight."""

from __future__ import annotations

import math

import numpy as np
import pytest
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.centroid import consensus_enabled, swarm_consensus_step
from swarm_bridge.flock.law import FlockLaw, swarm_command
from swarm_bridge.metrics import compute_metrics
from swarm_bridge.numsim import simulate

D = 12.0
TICK = 0.05  # s, the agent's 20 Hz tick


def lattice(rings: int, spacing: float = D) -> np.ndarray:
    """Positions (n, 2) of a triangular lattice patch: the centre and ``rings`` hex rings."""
    points = [[spacing * (i + 0.5 * j), spacing * j * math.sqrt(3) / 2]
              for i in range(-rings, rings + 1) for j in range(-rings, rings + 1)
              if abs(i + j) <= rings]
    return np.array(points)


def at_rest(positions: np.ndarray) -> np.ndarray:
    return np.concatenate([positions, np.zeros_like(positions)], axis=1)


def spaced_law(**overrides: object) -> FlockLaw:
    return config_law(load_config(None, {"flock.strategy": "spaced", **overrides}))


def test_estimates_of_a_lattice_wider_than_the_sight_agree_on_its_centroid() -> None:
    # 7 rings: 169 agents, 168 m across, more than twice the 80 m sight
    law = spaced_law(**{"flock.destination": [0.0, 0.0], "spaced.consensus_rate": 20.0})
    states = at_rest(lattice(7) + np.array([30.0, -20.0]))
    centroid = states[:, :2].mean(axis=0)
    offsets = np.zeros((states.shape[0], 2))
    first = swarm_consensus_step(law, states, offsets, TICK)
    spread_first = np.abs(states[:, :2] + first - centroid).max()
    offsets = first
    for _ in range(200):
        offsets = swarm_consensus_step(law, states, offsets, TICK)
        # symmetric weights: the mean of the estimates is the true centroid at every tick
        np.testing.assert_allclose(offsets.sum(axis=0), 0.0, atol=1e-8)
    assert spread_first > 20.0
    np.testing.assert_allclose(states[:, :2] + offsets, np.tile(centroid, (169, 1)), atol=0.05)


def test_an_agent_alone_keeps_its_own_position_as_its_estimate() -> None:
    law = spaced_law(**{"flock.destination": [50.0, 0.0], "spaced.consensus_rate": 20.0})
    # two agents farther apart than b = 80 m see nobody
    states = at_rest(np.array([[0.0, 0.0], [100.0, 0.0]]))
    offsets = swarm_consensus_step(law, states, np.zeros((2, 2)), TICK)
    np.testing.assert_array_equal(offsets, 0.0)


def test_agreed_estimates_leave_a_wide_lattice_at_its_destination_at_rest() -> None:
    # 5 rings: 91 agents, 120 m across; destination on the centroid, no goal tolerance
    law = spaced_law(**{"flock.destination": [0.0, 0.0], "spaced.goal_tolerance": 0.0,
                        "spaced.consensus_rate": 20.0})
    states = at_rest(lattice(5))
    agreed = np.zeros((states.shape[0], 2))  # every agent's estimate: the centroid (0, 0)
    np.testing.assert_allclose(swarm_command(law, states, agreed), 0.0, atol=1e-9)
    # each agent's own estimate leans toward its side of the lattice: the edge is pressed in
    own = swarm_command(law, states)
    edge = np.linalg.norm(states[:, :2], axis=1) > 4.5 * D
    inward = -np.einsum("nf,nf->n", own[edge], states[edge, :2]) / np.linalg.norm(
        states[edge, :2], axis=1)
    assert inward.min() > 0.1


def test_a_flock_with_agreed_estimates_stops_on_its_destination() -> None:
    config = load_config(None, {"swarm.n": 7, "flock.strategy": "spaced", "sim.duration": 40.0,
                                "flock.destination": [40.0, 40.0],
                                "spaced.goal_tolerance": 0.0, "spaced.consensus_rate": 20.0})
    initial = at_rest(lattice(1) + np.array([-10.0, 0.0]))
    result = simulate(config, np.arange(1, 8), initial, sampled=True)
    metrics = compute_metrics(result.times, result.states, dim=2, d=D, c=30.0,
                              destination=np.array([40.0, 40.0]), strategy="spaced", seed=None)
    assert metrics.navigation_error is not None and metrics.navigation_error < 0.5
    assert metrics.spacing_ratio == pytest.approx(1.0, abs=0.05)
    assert metrics.components == 1 and metrics.velocity_mismatch < 0.05


def test_consensus_only_where_spaced_navigates() -> None:
    assert consensus_enabled(spaced_law(**{"flock.destination": [1.0, 0.0],
                                           "spaced.consensus_rate": 20.0}))
    assert not consensus_enabled(spaced_law(**{"spaced.consensus_rate": 20.0}))
    assert not consensus_enabled(spaced_law(**{"flock.destination": [1.0, 0.0],
                                               "spaced.consensus_rate": 0.0}))
    assert not consensus_enabled(config_law(load_config(None, {
        "flock.strategy": "average", "flock.destination": [1.0, 0.0]})))


@pytest.mark.parametrize("value", [-1.0, math.nan, "fast"])
def test_bad_consensus_rates_are_rejected(value: object) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, {"spaced.consensus_rate": value})
    assert info.value.key == "spaced.consensus_rate"
