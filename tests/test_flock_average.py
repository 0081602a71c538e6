"""The paper's average strategy, as reconstructed in DESIGN section 1."""

from __future__ import annotations

import numpy as np
import pytest
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.flock.law import FlockLaw, agent_command, saturate, swarm_command
from swarm_bridge.metrics import compute_metrics
from swarm_bridge.numsim import simulate


def law_for(**overrides: object) -> FlockLaw:
    return config_law(load_config(None, overrides))


def run(initial: np.ndarray, **overrides: object):
    config = load_config(None, {"swarm.n": initial.shape[0], **overrides})
    result = simulate(config, np.arange(1, initial.shape[0] + 1), initial)
    dim = config.swarm.dim
    metrics = compute_metrics(result.times, result.states, dim=dim, d=config.flock.d,
                              c=config.flock.c,
                              destination=config.flock.destination,
                              strategy=config.flock.strategy, seed=None)
    return result, metrics


def test_two_agents_converge_to_distance_d_with_equal_velocity() -> None:
    initial = np.array([[0.0, 0.0, 1.0, -0.5], [25.0, 10.0, -0.5, 0.8]])
    result, metrics = run(initial, **{"sim.duration": 60.0})
    final = result.states[-1]
    assert np.linalg.norm(final[1, :2] - final[0, :2]) == pytest.approx(12.0, abs=0.05)
    assert np.linalg.norm(final[1, 2:] - final[0, 2:]) < 0.01
    assert metrics.components == 1


def test_two_agents_in_3d_converge_to_distance_d() -> None:
    initial = np.array([[0.0, 0.0, 0.0, 0, 0, 0], [10.0, 10.0, 10.0, 0, 0, 0]])
    result, _ = run(initial, **{"swarm.dim": 3, "sim.duration": 40.0})
    final = result.states[-1]
    assert np.linalg.norm(final[1, :3] - final[0, :3]) == pytest.approx(12.0, abs=0.05)


def test_integration_method_follows_sim_integration() -> None:
    initial = np.array([[0.0, 0.0, 1.0, -0.5], [25.0, 10.0, -0.5, 0.8]])
    runs = {}
    for method, sampled in (("hold", True), ("rk4", False)):
        config = load_config(None, {"swarm.n": 2, "sim.duration": 30.0,
                                    "sim.integration": method})
        runs[method] = simulate(config, np.array([1, 2]), initial)
        explicit = simulate(config, np.array([1, 2]), initial, sampled=sampled)
        np.testing.assert_array_equal(runs[method].states, explicit.states)
        final = runs[method].states[-1]
        assert np.linalg.norm(final[1, :2] - final[0, :2]) == pytest.approx(12.0, abs=0.1)
    # the held command is a different controller from the continuous law: close, not equal
    gap = np.abs(runs["hold"].states - runs["rk4"].states).max()
    assert 0.0 < gap < 1.0


def test_lone_agent_brakes() -> None:
    law = law_for()
    own = np.array([5.0, -3.0, 2.0, 1.0])
    command = agent_command(law, own, np.empty((0, 4)))
    np.testing.assert_allclose(command, -law.K[:, 2:] @ own[2:])
    result, _ = run(own[None, :], **{"sim.duration": 20.0})
    assert np.linalg.norm(result.states[-1, 0, 2:]) < 1e-3
    # Braking never moves it back: it stops ahead of where it started.
    assert result.states[-1, 0, 0] > own[0]


def test_neighbour_out_of_sight_is_ignored() -> None:
    law = law_for()
    own = np.array([0.0, 0.0, 0.0, 0.0])
    far = np.array([[100.0, 0.0, 0.0, 0.0]])  # beyond b = 80 m
    np.testing.assert_allclose(agent_command(law, own, far), [0.0, 0.0])


def test_aggregation_joins_what_the_neighbourhood_alone_leaves_apart() -> None:
    # Two pairs 50 m apart: beyond c = 30 m, within b = 80 m.
    initial = np.array([[0.0, 0.0, 0, 0], [12.0, 0.0, 0, 0],
                        [0.0, 50.0, 0, 0], [12.0, 50.0, 0, 0]])
    _, apart = run(initial, **{"flock.aggregation": False, "sim.duration": 40.0})
    _, joined = run(initial, **{"flock.aggregation": True, "sim.duration": 40.0})
    assert apart.components == 2
    assert joined.components == 1


def test_navigation_brings_the_centroid_to_the_destination(configs_dir) -> None:
    config = load_config(configs_dir / "navigation.toml", {"sim.duration": 60.0})
    from swarm_bridge.scenario import draw_initial

    sysids, initial = draw_initial(config)
    result = simulate(config, sysids, initial)
    centroid = result.states[-1, :, :2].mean(axis=0)
    assert np.linalg.norm(centroid - np.array([40.0, 40.0])) < 0.5


def test_navigation_term_is_added_to_the_brake() -> None:
    law = law_for(**{"flock.destination": [40.0, 40.0]})
    own = np.array([0.0, 0.0, 0.0, 0.0])
    command = agent_command(law, own, np.empty((0, 4)))
    # At rest with no neighbour, the brake term is zero: only navigation acts, limited.
    expected = saturate((-(own - law.goal) @ law.K_g.T)[None, :], law.max_accel)[0]
    np.testing.assert_allclose(command, expected)
    assert np.linalg.norm(command) == pytest.approx(law.max_accel)


def test_swarm_command_equals_each_agents_own_command() -> None:
    rng = np.random.default_rng(3)
    states = np.concatenate([rng.uniform(-60, 60, (12, 2)), rng.normal(0, 1, (12, 2))], axis=1)
    law = law_for()
    batch = swarm_command(law, states)
    for i in range(states.shape[0]):
        own = states[i]
        neighbours = np.delete(states, i, axis=0)
        np.testing.assert_allclose(batch[i], agent_command(law, own, neighbours), atol=1e-12)


def test_command_limit_scales_to_max_accel_keeping_direction() -> None:
    command = np.array([[30.0, 40.0], [1.0, 1.0]])
    limited = saturate(command, 5.0)
    np.testing.assert_allclose(limited[0], [3.0, 4.0])
    np.testing.assert_allclose(limited[1], [1.0, 1.0])
    np.testing.assert_allclose(saturate(command, float("inf")), command)
    rng = np.random.default_rng(0)
    states = np.concatenate([rng.uniform(-60, 60, (30, 2)), rng.normal(0, 5, (30, 2))], axis=1)
    norms = np.linalg.norm(swarm_command(law_for(), states), axis=1)
    assert norms.max() <= 5.0 + 1e-9
