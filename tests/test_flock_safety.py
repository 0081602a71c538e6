"""The barrier-certificate safety filter (swarm_bridge.flock.safety) and its config."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.law import agent_command, swarm_command
from swarm_bridge.flock.safety import SafetyFilter, finite_rows, stacked_qp
from swarm_bridge.numsim import hold_step, simulate
from swarm_bridge.scenario import draw_initial


def barrier_values(positions: np.ndarray, velocities: np.ndarray, distance: float,
                   alpha: float) -> np.ndarray:
    """Pairwise ``h_ij`` (N, N), m/s, of a swarm (diagonal ``inf``); >= 0 on the safe set.

    An oracle written apart from :meth:`SafetyFilter.constraints` (no margin); ``alpha``
    is each agent's braking acceleration (m/s^2), ``distance`` Ds (m).
    """
    dp = positions[:, None, :] - positions[None, :, :]
    dv = velocities[:, None, :] - velocities[None, :, :]
    rho = np.sqrt(np.einsum("ijf,ijf->ij", dp, dp))
    np.fill_diagonal(rho, np.inf)
    pv = np.einsum("ijf,ijf->ij", dp, dv) / rho
    with np.errstate(invalid="ignore"):
        h = np.sqrt(4.0 * alpha * np.maximum(rho - distance, 0.0)) + pv
    h[rho < distance] = -np.inf
    np.fill_diagonal(h, np.inf)
    return h


DS = 6.0
TICK = 0.05  # s: the agent's 20 Hz control tick, command held in between
SUBSTEPS = 5


def make_filter(**kwargs: object) -> SafetyFilter:
    return SafetyFilter(dim=2, distance=DS, max_accel=5.0, **kwargs)  # type: ignore[arg-type]


def run_filtered(safety: SafetyFilter, states: np.ndarray, nominal_fn, seconds: float) -> float:
    """Closed loop at the agent tick with exact integration; returns the min distance (m)."""
    n = states.shape[0]
    valid = ~np.eye(n, dtype=bool)
    smallest = math.inf
    for _ in range(round(seconds / TICK)):
        others = np.broadcast_to(states[None], (n, n, 4))
        command = safety(states, others, valid, nominal_fn(states))
        assert np.all(np.isfinite(command))
        assert np.all(np.linalg.norm(command, axis=1) <= 5.0 + 1e-6)
        for _ in range(SUBSTEPS):
            states = hold_step(states, command, TICK / SUBSTEPS)
            dist = np.linalg.norm(states[:, None, :2] - states[None, :, :2], axis=2)
            np.fill_diagonal(dist, np.inf)
            smallest = min(smallest, float(dist.min()))
    return smallest


def toward_each_other(states: np.ndarray) -> np.ndarray:
    """Every agent accelerates at 5 m/s^2 toward the centroid of the others (a crush)."""
    n = states.shape[0]
    centroid = (states[:, :2].sum(axis=0)[None, :] - states[:, :2]) / max(n - 1, 1)
    direction = centroid - states[:, :2]
    return 5.0 * direction / np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)


@settings(deadline=None, max_examples=40)
@given(gap=st.floats(8.0, 60.0), lateral=st.floats(-3.0, 3.0),
       speed_a=st.floats(0.0, 8.0), speed_b=st.floats(0.0, 8.0))
def test_head_on_encounters_never_come_inside_the_safety_distance(
        gap: float, lateral: float, speed_a: float, speed_b: float) -> None:
    safety = make_filter()
    states = np.array([[0.0, 0.0, speed_a, 0.0], [gap, lateral, -speed_b, 0.0]])
    # only states from which braking within the bounds can still avoid Ds
    h = barrier_values(states[:, :2], states[:, 2:], DS, safety.alpha)
    if not np.all(h >= 0.0):
        return
    assert run_filtered(safety, states, toward_each_other, 6.0) >= DS - 1e-6


@settings(deadline=None, max_examples=25)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 6))
def test_crowded_encounters_never_come_inside_the_safety_distance(seed: int, n: int) -> None:
    safety = make_filter()
    rng = np.random.default_rng(seed)
    for _ in range(1000):  # random states within the acceleration bounds
        states = np.concatenate([rng.uniform(-20.0, 20.0, (n, 2)),
                                 rng.uniform(-3.0, 3.0, (n, 2))], axis=1)
        if np.all(barrier_values(states[:, :2], states[:, 2:], DS, safety.alpha) >= 0.0):
            break
    else:
        return
    assert run_filtered(safety, states, toward_each_other, 5.0) >= DS - 1e-6


def test_nominal_is_returned_untouched_when_no_constraint_is_active() -> None:
    safety = make_filter(speed_limit=10.0, box=(-500.0, 500.0, -500.0, 500.0))
    rng = np.random.default_rng(3)
    own = np.concatenate([np.stack([40.0 * np.arange(8), np.zeros(8)], axis=1),
                          rng.uniform(-1, 1, (8, 2))], axis=1)
    others = np.broadcast_to(own[None], (8, 8, 4))
    valid = ~np.eye(8, dtype=bool)
    nominal = rng.uniform(-1.0, 1.0, (8, 2))
    out = safety(own, others, valid, nominal)
    assert np.array_equal(out, nominal)
    assert safety.stats.modified == 0 and safety.stats.solves == 0
    assert safety.stats.agent_ticks == 8


def test_active_barrier_is_met_and_the_change_is_minimal() -> None:
    safety = make_filter()
    own = np.array([[0.0, 0.0, 3.0, 0.0]])
    others = np.array([[[20.0, 0.0, -3.0, 0.0]]])
    nominal = np.array([[5.0, 0.0]])
    G, h = safety.constraints(own, others, np.ones((1, 1), dtype=bool))
    out = safety(own, others, np.ones((1, 1), dtype=bool), nominal)
    assert safety.stats.modified == 1 and safety.stats.infeasible == 0
    assert np.all(np.einsum("mcf,mf->mc", G, out) <= h + 1e-6)
    assert out[0, 0] < 0.0  # braking away from the oncoming neighbour
    assert abs(out[0, 1]) < 1e-6  # nothing sideways: the projection is along the row


def test_squeezed_agent_takes_the_fallback_and_stays_finite() -> None:
    safety = make_filter()
    own = np.array([[0.0, 0.0, 0.0, 0.0]])
    others = np.array([[[6.5, 0.0, -4.0, 0.0], [-6.5, 0.0, 4.0, 0.0]]])
    out = safety(own, others, np.ones((1, 2), dtype=bool), np.array([[1.0, 0.0]]))
    assert safety.stats.infeasible == 1
    assert np.all(np.isfinite(out)) and np.linalg.norm(out) <= 5.0 + 1e-6
    assert abs(out[0, 0]) < 1e-3  # both sides violated equally: no push toward either


def test_non_finite_input_never_gives_nan() -> None:
    safety = make_filter()
    own = np.array([[0.0, 0.0, 1.0, 0.0], [math.nan, 0.0, 0.0, 0.0]])
    others = np.array([[[math.nan, 1.0, 0.0, 0.0], [30.0, 0.0, 0.0, 0.0]],
                       [[0.0, 0.0, 1.0, 0.0], [30.0, 0.0, 0.0, 0.0]]])
    nominal = np.array([[1.0, 0.0], [1.0, 1.0]])
    out = safety(own, others, np.ones((2, 2), dtype=bool), nominal)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], [1.0, 0.0])  # the NaN neighbour slot is ignored
    np.testing.assert_array_equal(out[1], [0.0, 0.0])
    assert safety.stats.invalid == 1


def test_speed_barrier_and_geofence_hold_in_the_loop() -> None:
    safety = make_filter(speed_limit=4.0, box=(-20.0, 20.0, -20.0, 20.0))
    states = np.array([[0.0, 0.0, 3.0, 1.0]])
    push = np.array([[5.0, 0.0]])
    top_speed, furthest = 0.0, 0.0
    for _ in range(200):
        command = safety(states, np.zeros((1, 0, 4)), np.zeros((1, 0), dtype=bool), push)
        states = hold_step(states, command, TICK)
        top_speed = max(top_speed, float(np.linalg.norm(states[0, 2:])))
        furthest = max(furthest, float(states[0, 0]))
    assert top_speed <= 4.0 + 0.05
    assert furthest <= 20.0


def test_circular_geofence_keeps_the_agent_inside() -> None:
    safety = make_filter(circle=(0.0, 0.0, 25.0))
    states = np.array([[0.0, 0.0, 2.0, 6.0]])
    for _ in range(200):
        command = safety(states, np.zeros((1, 0, 4)), np.zeros((1, 0), dtype=bool),
                         np.array([[1.0, 3.0]]))
        states = hold_step(states, command, TICK)
        assert np.linalg.norm(states[0, :2]) <= 25.0


def test_batched_filter_equals_one_agent_at_a_time() -> None:
    rng = np.random.default_rng(7)
    own = np.concatenate([rng.uniform(-12, 12, (6, 2)), rng.uniform(-3, 3, (6, 2))], axis=1)
    others = np.broadcast_to(own[None], (6, 6, 4))
    valid = ~np.eye(6, dtype=bool)
    nominal = rng.uniform(-5, 5, (6, 2))
    nominal *= np.minimum(1.0, 5.0 / np.linalg.norm(nominal, axis=1))[:, None]
    batched = make_filter()(own, others, valid, nominal)
    single = np.vstack([make_filter()(own[i:i + 1], others[i:i + 1], valid[i:i + 1],
                                      nominal[i:i + 1]) for i in range(6)])
    np.testing.assert_allclose(batched, single, atol=1e-3)


def test_qpsolvers_path_agrees_with_direct_clarabel() -> None:
    import qpsolvers

    rng = np.random.default_rng(11)
    safety = make_filter()
    own = np.concatenate([rng.uniform(-10, 10, (5, 2)), rng.uniform(-3, 3, (5, 2))], axis=1)
    G, h = safety.constraints(own, np.broadcast_to(own[None], (5, 5, 4)), ~np.eye(5, dtype=bool))
    nominal = np.tile([[3.0, 3.0]], (5, 1))
    normals, offsets = safety._normals, safety._offsets  # type: ignore[attr-defined]
    direct = safety._solve(*finite_rows(G, h), nominal, own)
    P, q, A, b = stacked_qp(G, h, normals, offsets, nominal)
    via = qpsolvers.solve_qp(P, q, A, b, solver="clarabel").reshape(5, 3)[:, :2]
    np.testing.assert_allclose(direct, via, atol=1e-4)


def test_stacked_qp_is_block_diagonal_with_one_slack_per_agent() -> None:
    G = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.0, -1.0], [0.0, 0.0]]])
    h = np.array([[0.5, np.inf], [1.0, np.inf]])
    normals = np.eye(2)
    P, q, A, b = stacked_qp(G, h, normals, np.ones(2), np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert A.shape == (2 * (1 + 2 + 1), 2 * 3) and P.shape == (6, 6)
    dense = A.toarray()
    assert not dense[:4, 3:].any() and not dense[4:, :3].any()
    np.testing.assert_array_equal(q, [-1.0, -2.0, 1e4, -3.0, -4.0, 1e4])
    np.testing.assert_array_equal(b[:4], [0.5, 1.0, 1.0, 0.0])


def test_filtered_swarm_from_drawn_states_keeps_its_distance() -> None:
    config = load_config(None, {"swarm.n": 12, "flock.strategy": "average",
                                "safety.enabled": True, "sim.duration": 15.0,
                                "scenario.square": [-25.0, 25.0]})
    sysids, initial = draw_initial(config)
    law = config_law(config)
    result = simulate(config, sysids, initial, law=law)
    p = result.states[..., :2]
    dist = np.linalg.norm(p[:, :, None] - p[:, None], axis=3)
    dist[:, np.arange(12), np.arange(12)] = np.inf
    assert dist.min() >= DS - 0.05
    assert law.safety is not None and law.safety.stats.modified > 0
    assert np.all(np.isfinite(swarm_command(law, result.states[-1])))


def test_drawn_initial_states_are_at_least_the_safety_distance_apart() -> None:
    config = load_config(None, {"swarm.n": 100, "swarm.seed": 5})
    _, states = draw_initial(config)
    dist = np.linalg.norm(states[:, None, :2] - states[None, :, :2], axis=2)
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= 6.0
    bigger = load_config(None, {"swarm.n": 30, "safety.distance": 9.0})
    _, states = draw_initial(bigger)
    dist = np.linalg.norm(states[:, None, :2] - states[None, :, :2], axis=2)
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= 9.0


def test_from_sections_defaults_follow_the_flock() -> None:
    config = load_config(None, {"safety.enabled": True, "flock.d": 10.0, "flock.max_accel": 4.0})
    safety = config_law(config).safety
    assert safety is not None
    assert safety.distance == 5.0 and safety.max_accel == 4.0
    assert safety.alpha == pytest.approx(0.5 * 4.0 * math.cos(math.pi / 16))
    assert config_law(load_config(None)).safety is None


@pytest.mark.parametrize(("key", "value"), [
    ("safety.distance", 12.0), ("safety.distance", -1.0), ("safety.max_accel", -2.0),
    ("safety.speed_limit", 0.0), ("safety.gamma", 0.0), ("safety.gamma_speed", -1.0),
    ("safety.geofence_box", [10.0, -10.0, -5.0, 5.0]), ("safety.geofence_circle", [0, 0, -3]),
    ("safety.sides", 3), ("safety.brake_ratio", 0.0), ("safety.brake_ratio", 1.5),
    ("safety.solver", "no-such-solver"), ("safety.enabled", "yes"),
])
def test_bad_safety_values_are_rejected(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, {key: value})
    assert info.value.key == key


def test_filter_needs_a_finite_bound() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, {"safety.enabled": True, "flock.max_accel": "inf"})
    assert info.value.key == "safety.max_accel"


def test_live_entry_point_filters_with_neighbour_velocities() -> None:
    # agent_command is what the live agent calls: the filter must see the velocities.
    # A destination far east makes the nominal command a full 5 m/s^2 east.
    law = config_law(load_config(None, {"safety.enabled": True,
                                                  "flock.destination": [100.0, 0.0]}))
    unfiltered = dataclasses.replace(law, safety=None)
    own = np.zeros(4)
    still = np.array([[20.0, 0.0, 0.0, 0.0]])
    oncoming = np.array([[20.0, 0.0, -8.0, 0.0]])
    np.testing.assert_array_equal(agent_command(law, own, still),
                                  agent_command(unfiltered, own, still))
    assert agent_command(unfiltered, own, oncoming)[0] == pytest.approx(5.0)
    assert agent_command(law, own, oncoming)[0] < -2.0  # brakes for the closing speed
    bad = np.array([[math.nan, 0.0, 0.0, 0.0], [20.0, 0.0, -8.0, 0.0]])
    assert np.all(np.isfinite(agent_command(law, own, bad)))


def test_the_law_loads_its_filters_solver_when_built() -> None:
    # a live agent must not wait a third of a second for the import at its first QP
    # that needs the solver; the simulator (load_solver=False) leaves it to that QP
    code = ("import sys\n"
            "from pathlib import Path\n"
            "from swarm_bridge.config import load_config\n"
            "from swarm_bridge.flock.law import FlockLaw\n"
            "c = load_config(Path('configs/spaced.toml'))\n"
            "FlockLaw.from_sections(c.flock, 2, safety=c.safety, load_solver=False)\n"
            "print('clarabel' in sys.modules)\n"
            "FlockLaw.from_sections(c.flock, 2, safety=c.safety)\n"
            "print('clarabel' in sys.modules and 'scipy.sparse' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True, cwd=Path(__file__).resolve().parent.parent)
    assert done.stdout.split() == ["False", "True"]
