"""Obstacles: the cylinder geometry, the filter's barriers, the strategy's way round
them, the config tables, the drawn initial states and the clearance metric."""

from __future__ import annotations

import numpy as np
import pytest
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.law import swarm_command
from swarm_bridge.flock.obstacles import Cylinders, clearance, steer, surface_geometry
from swarm_bridge.flock.safety import SafetyFilter
from swarm_bridge.metrics import compute_metrics
from swarm_bridge.numsim import hold_step
from swarm_bridge.scenario import draw_initial

TICK = 0.05  # s: the agent's control tick


def test_surface_geometry_is_horizontal_and_signed() -> None:
    cylinders = Cylinders.of(((10.0, 0.0, 4.0),))
    positions = np.array([[0.0, 0.0, 50.0], [11.0, 0.0, 3.0]])
    surface = surface_geometry(positions, cylinders)
    np.testing.assert_allclose(surface.clearance[:, 0], [6.0, -3.0])
    np.testing.assert_allclose(surface.normal[0, 0], [-1.0, 0.0, 0.0])
    assert clearance(positions, cylinders) == pytest.approx(-3.0)
    assert clearance(positions, Cylinders.of(())) == float("inf")


def test_filter_keeps_an_agent_driven_at_an_obstacle_outside_it() -> None:
    safety = SafetyFilter(dim=2, distance=6.0, max_accel=5.0, obstacles=((20.0, 0.0, 5.0),))
    states = np.array([[0.0, 0.3, 6.0, 0.0]])
    nearest = np.inf
    for _ in range(200):
        command = safety(states, np.zeros((1, 0, 4)), np.zeros((1, 0), dtype=bool),
                         np.array([[5.0, 0.0]]))
        assert np.linalg.norm(command) <= 5.0 + 1e-6
        states = hold_step(states, command, TICK)
        nearest = min(nearest, float(np.linalg.norm(states[0, :2] - [20.0, 0.0])) - 5.0)
    assert nearest >= 0.0


def test_filter_leaves_a_far_agent_untouched() -> None:
    safety = SafetyFilter(dim=2, distance=6.0, max_accel=5.0, obstacles=((200.0, 0.0, 5.0),))
    nominal = np.array([[1.0, 2.0]])
    out = safety(np.array([[0.0, 0.0, 1.0, 0.0]]), np.zeros((1, 0, 4)),
                 np.zeros((1, 0), dtype=bool), nominal)
    np.testing.assert_array_equal(out, nominal)
    assert safety.stats.modified == 0


def test_steer_turns_a_reference_headed_at_the_axis_and_keeps_its_speed() -> None:
    cylinders = Cylinders.of(((10.0, 0.0, 5.0),))
    positions = np.array([[5.0, 0.0], [-100.0, 0.0]])  # on the surface; far away
    velocity = np.array([[3.0, 0.0], [3.0, 0.0]])
    shift, turned = steer(positions, velocity, cylinders, reach=12.0, look=24.0)
    assert turned[0, 0] == pytest.approx(0.0, abs=1e-9)  # nothing left toward the axis
    assert np.linalg.norm(turned[0]) == pytest.approx(3.0)
    assert shift[0, 0] < 0.0 and shift[0, 1] == pytest.approx(0.0)
    np.testing.assert_array_equal(turned[1], velocity[1])
    np.testing.assert_array_equal(shift[1], [0.0, 0.0])


def test_obstacle_tables_load_and_bad_ones_are_rejected(tmp_path) -> None:
    good = tmp_path / "good.toml"
    good.write_text("[[obstacle]]\ncenter = [1.0, 2.0]\nradius = 3.0\n"
                    "[[obstacle]]\ncenter = [4.0, 5.0]\nradius = 6.0\n")
    assert load_config(good).obstacles == ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    assert load_config(None).obstacles == ()
    for text, key in (("[[obstacle]]\ncenter = [0.0, 0.0]\nradius = -1.0\n", "obstacle[0].radius"),
                      ("[[obstacle]]\ncentre = [0.0, 0.0]\n", "obstacle[0].centre"),
                      ("[[obstacle]]\ncenter = [0.0]\n", "obstacle[0].center"),
                      ("obstacle = 3\n", "obstacle")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError) as info:
            load_config(bad)
        assert info.value.key == key


def test_drawn_agents_start_outside_the_obstacles(configs_dir) -> None:
    config = load_config(configs_dir / "obstacles.toml", {"swarm.n": 50,
                                                          "scenario.square": [-10.0, 60.0]})
    _, states = draw_initial(config)
    assert clearance(states[:, :2], Cylinders.of(config.obstacles)) >= 6.0


def test_clearance_metric_is_null_without_obstacles_and_signed_with_them() -> None:
    states = np.zeros((2, 2, 4))
    states[:, 1, 0] = 3.0
    common = dict(dim=2, d=12.0, c=30.0, destination=None, strategy="spaced", seed=1)
    assert compute_metrics(np.array([0.0, 1.0]), states, **common).obstacle_clearance is None
    m = compute_metrics(np.array([0.0, 1.0]), states, obstacles=((3.0, 0.0, 1.0),), **common)
    assert m.obstacle_clearance == pytest.approx(-1.0)
    assert m.to_json()["obstacle_clearance"] == pytest.approx(-1.0)


def test_spaced_flock_reaches_a_destination_behind_two_cylinders(configs_dir) -> None:
    config = load_config(configs_dir / "obstacles.toml", {"swarm.n": 8, "swarm.seed": 2})
    law = config_law(config)
    _, states = draw_initial(config)
    cylinders = Cylinders.of(config.obstacles)
    nearest = np.inf
    for _ in range(round(80.0 / TICK)):
        states = hold_step(states, swarm_command(law, states), TICK)
        nearest = min(nearest, clearance(states[:, :2], cylinders))
    assert nearest >= 0.0
    centroid = states[:, :2].mean(axis=0)
    assert np.linalg.norm(centroid - np.array(config.flock.destination)) < 12.0
