"""3-D flocks: the reference and the lattice in 3-D, the altitude bounds (config, the safety
filter's floor and ceiling barriers, the drawn scenario) and ``sim`` of the shipped config."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from law_support import config_law

from swarm_bridge.cli import main
from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.law import swarm_command
from swarm_bridge.flock.safety import SafetyFilter
from swarm_bridge.flock.spaced import spaced_terms
from swarm_bridge.numsim import hold_step
from swarm_bridge.report import read_trajectory_csv
from swarm_bridge.scenario import draw_initial

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "spaced-3d.toml"
D = 12.0
FLOOR, CEILING = 5.0, 40.0
TICK = 0.05  # s: the agent's 20 Hz tick, command held in between
SUBSTEPS = 5


def spaced_3d(**overrides: object):
    """The law of ``configs/spaced-3d.toml`` with ``overrides``."""
    return config_law(load_config(CONFIG, overrides))


def tetrahedron(edge: float, centre: tuple[float, float, float]) -> np.ndarray:
    """Four points (4, 3), m, pairwise ``edge`` apart: a cell of the 3-D lattice."""
    unit = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]])
    return np.asarray(centre) + unit * edge / (2.0 * math.sqrt(2.0))


def test_a_3d_lattice_cell_at_rest_is_an_equilibrium_of_spaced() -> None:
    law = spaced_3d(**{"safety.enabled": False})
    states = np.concatenate([tetrahedron(D, (0.0, 0.0, 20.0)), np.zeros((4, 3))], axis=1)
    assert np.allclose(np.linalg.norm(states[0, :3] - states[1, :3]), D)
    np.testing.assert_allclose(swarm_command(law, states), 0.0, atol=1e-9)


def test_spaced_pushes_a_vertically_compressed_pair_apart_along_up() -> None:
    law = spaced_3d(**{"safety.enabled": False})
    states = np.zeros((2, 6))
    states[:, 2] = [15.0, 15.0 + 0.6 * D]  # one above the other, closer than d
    command = swarm_command(law, states)
    shift = spaced_terms(law, states, np.broadcast_to(states[None], (2, 2, 6)),
                         ~np.eye(2, dtype=bool)).shift
    assert shift[0, 2] < 0.0 < shift[1, 2]  # the lower one down, the upper one up
    assert command[0, 2] < 0.0 < command[1, 2]
    np.testing.assert_allclose(command[:, :2], 0.0, atol=1e-12)


def test_the_3d_draw_spreads_the_altitudes_inside_the_bounds() -> None:
    config = load_config(CONFIG, {"swarm.n": 30})
    _, states = draw_initial(config)
    lo, hi = config.initial_altitudes
    assert states.shape == (30, 6)
    assert np.all((states[:, 2] >= lo) & (states[:, 2] <= hi))
    assert states[:, 2].std() > 3.0
    assert FLOOR <= lo < hi <= CEILING


@pytest.mark.parametrize(("overrides", "key"), [
    ({"swarm.min_altitude": 40.0, "swarm.max_altitude": 40.0}, "swarm.min_altitude"),
    ({"swarm.min_altitude": -1.0}, "swarm.min_altitude"),
    ({"swarm.altitude": 50.0}, "swarm.altitude"),
    ({"agent.altitude": 3.0}, "agent.altitude"),
    ({"scenario.altitudes": [2.0, 30.0]}, "scenario.altitudes"),
    ({"scenario.altitudes": [30.0, 10.0]}, "scenario.altitudes"),
    ({"flock.destination": [0.0, 0.0, 60.0]}, "flock.destination"),
])
def test_altitude_bounds_are_validated(overrides: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(CONFIG, overrides)
    assert err.value.key == key


def test_a_planar_flock_takes_no_agent_altitude() -> None:
    with pytest.raises(ConfigError) as err:
        load_config(CONFIG.with_name("spaced.toml"), {"agent.altitude": 12.0})
    assert err.value.key == "agent.altitude"
    assert load_config(CONFIG.with_name("spaced.toml")).altitude_bounds is None


def test_the_filter_of_a_3d_config_has_the_altitude_bounds() -> None:
    law = spaced_3d()
    assert law.safety is not None and law.safety.altitudes == (FLOOR, CEILING)
    with pytest.raises(ValueError, match="3-D"):
        SafetyFilter(dim=2, distance=6.0, max_accel=5.0, altitudes=(FLOOR, CEILING))


def altitude_filter() -> SafetyFilter:
    return SafetyFilter(dim=3, distance=6.0, max_accel=5.0, altitudes=(FLOOR, CEILING))


def stoppable(z: float, vz: float, alpha: float) -> bool:
    """The vehicle can still brake at ``alpha`` before either bound (the barrier's safe set,
    its margin left out)."""
    below, above = z - FLOOR, CEILING - z
    return (below >= 0.0 and above >= 0.0 and (vz >= 0.0 or vz * vz <= 2.0 * alpha * below)
            and (vz <= 0.0 or vz * vz <= 2.0 * alpha * above))


@settings(max_examples=30, deadline=None)
@given(z=st.floats(FLOOR + 0.3, CEILING - 0.3), vz=st.floats(-6.0, 6.0),
       vh=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
       push=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
       strength=st.floats(0.0, 10.0))
def test_the_filtered_command_never_drives_a_vehicle_through_a_bound(
        z: float, vz: float, vh: tuple[float, float], push: tuple[float, float, float],
        strength: float) -> None:
    safety = altitude_filter()
    state = np.array([[0.0, 0.0, z, vh[0], vh[1], vz]])
    if not stoppable(z, vz, safety.alpha):
        return  # no bounded command can save a vehicle that cannot brake in time
    direction = np.asarray(push)
    nominal = strength * direction / max(np.linalg.norm(direction), 1e-9)
    for _ in range(round(4.0 / TICK)):  # a nominal command held on, e.g. into the floor
        command = safety(state, np.zeros((1, 0, 6)), np.zeros((1, 0), dtype=bool),
                         nominal[None, :])
        assert np.all(np.isfinite(command))
        assert np.linalg.norm(command) <= 5.0 + 1e-6
        for _ in range(SUBSTEPS):
            state = hold_step(state, command, TICK / SUBSTEPS)
            assert FLOOR <= state[0, 2] <= CEILING, state


def test_the_floor_lets_a_command_away_from_it_through_untouched() -> None:
    safety = altitude_filter()
    state = np.array([[0.0, 0.0, FLOOR + 1.0, 0.0, 0.0, 0.0]])
    up = np.array([[1.0, 0.0, 2.0]])
    np.testing.assert_array_equal(
        safety(state, np.zeros((1, 0, 6)), np.zeros((1, 0), dtype=bool), up), up)
    assert safety.stats.modified == 0


def test_sim_flies_one_3d_flock_inside_the_altitude_bounds(tmp_path: Path,
                                                           configs_dir: Path) -> None:
    out = tmp_path / "run"
    assert main(["sim", "--config", str(configs_dir / "spaced-3d.toml"), "--n", "8",
                 "--duration", "40", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["components"] == 1
    assert metrics["min_separation"] >= 6.0  # Ds
    assert 0.85 <= metrics["spacing_ratio"] <= 1.15
    assert FLOOR <= metrics["altitude_min"] < metrics["altitude_max"] <= CEILING
    _, _, states = read_trajectory_csv(out / "trajectory.csv")
    assert states[-1, :, 2].std() > 2.0  # a 3-D flock, not a layer
    separation = np.linalg.norm(states[-1, :, None, :3] - states[-1, None, :, :3], axis=-1)
    np.fill_diagonal(separation, np.inf)
    nearest_vertical = np.abs(states[-1, :, 2] - states[-1, separation.argmin(axis=1), 2])
    assert nearest_vertical.max() > 1.0  # some nearest neighbours are above or below
