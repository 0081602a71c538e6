"""The strategy registry and each strategy's equilibria on small known configurations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.law import FlockLaw, agent_command, swarm_command
from swarm_bridge.flock.olfati_saber import bump, phi, phi_alpha, sigma_norm
from swarm_bridge.flock.spaced import spaced_terms
from swarm_bridge.flock.strategies import get_strategy, register, strategy_names
from swarm_bridge.metrics import compute_metrics
from swarm_bridge.numsim import simulate

D = 12.0
ARRIVAL = {"spaced.arrival_gain": 0.7}
"""The braking, relative approach at the measured gain (the default, set here explicitly)."""


def law_for(strategy: str, **overrides: object) -> FlockLaw:
    return config_law(load_config(None, {"flock.strategy": strategy, **overrides}))


def lattice(rings: int, spacing: float = D) -> np.ndarray:
    """Positions (n, 2) of a triangular lattice patch: the centre and ``rings`` hex rings."""
    points = []
    for i in range(-rings, rings + 1):
        for j in range(-rings, rings + 1):
            if abs(i + j) <= rings:
                points.append([spacing * (i + 0.5 * j), spacing * j * math.sqrt(3) / 2])
    return np.array(points)


def at_rest(positions: np.ndarray, velocity: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    return np.concatenate([positions, np.tile(velocity, (positions.shape[0], 1))], axis=1)


def test_registry_holds_the_three_strategies() -> None:
    assert {"average", "olfati-saber", "spaced"} <= set(strategy_names())
    with pytest.raises(KeyError, match="known: average"):
        get_strategy("nope")
    with pytest.raises(ValueError, match="twice"):
        register("average")(lambda *a: None)  # type: ignore[arg-type,return-value]


@pytest.mark.parametrize("strategy", ["average", "olfati-saber", "spaced"])
def test_two_agents_at_d_at_rest_get_zero_command(strategy: str) -> None:
    law = law_for(strategy)
    states = at_rest(np.array([[0.0, 0.0], [D, 0.0]]))
    np.testing.assert_allclose(swarm_command(law, states), 0.0, atol=1e-9)


@pytest.mark.parametrize("strategy", ["average", "olfati-saber"])
def test_two_agents_at_d_with_equal_velocity_get_zero_command(strategy: str) -> None:
    law = law_for(strategy)
    states = at_rest(np.array([[0.0, 0.0], [0.0, D]]), (1.5, -0.5))
    np.testing.assert_allclose(swarm_command(law, states), 0.0, atol=1e-9)


def test_spaced_pair_with_equal_velocity_brakes_together() -> None:
    # spaced anchors an aggregating flock at rest: both get the same braking command,
    # so the pair keeps its spacing while it stops.
    law = law_for("spaced")
    states = at_rest(np.array([[0.0, 0.0], [0.0, D]]), (1.5, -0.5))
    command = swarm_command(law, states)
    np.testing.assert_allclose(command[0], command[1], atol=1e-12)
    assert command[0] @ np.array([1.5, -0.5]) < 0.0


@pytest.mark.parametrize(("strategy", "rings"), [("spaced", 1), ("spaced", 3),
                                                 ("olfati-saber", 1), ("olfati-saber", 2)])
def test_triangular_lattice_at_d_is_an_equilibrium(strategy: str, rings: int) -> None:
    law = law_for(strategy)
    command = swarm_command(law, at_rest(lattice(rings)))
    np.testing.assert_allclose(command, 0.0, atol=1e-9)


def test_average_compresses_a_lattice_but_spaced_does_not() -> None:
    states = at_rest(lattice(2))
    pulled = swarm_command(law_for("average"), states)
    assert np.max(np.linalg.norm(pulled, axis=1)) > 1.0  # the paper's known weakness
    np.testing.assert_allclose(swarm_command(law_for("spaced"), states), 0.0, atol=1e-9)


def test_spaced_local_anchor_damps_common_motion_not_relative_motion() -> None:
    # local_anchor brakes the mean velocity of an agent and its shell neighbours: a pair
    # coasting together brakes harder, a pair moving apart symmetrically (mean 0) not at all
    plain, local = law_for("spaced"), law_for("spaced", **{"spaced.local_anchor": 2.5})
    positions = np.array([[0.0, 0.0], [D, 0.0]])
    coasting = at_rest(positions, (1.5, -0.5))
    braked, more = swarm_command(plain, coasting), swarm_command(local, coasting)
    np.testing.assert_allclose(more[0], more[1], atol=1e-12)
    assert more[0] @ np.array([1.5, -0.5]) < braked[0] @ np.array([1.5, -0.5]) < 0.0
    apart = np.concatenate([positions, [[-1.0, 0.0], [1.0, 0.0]]], axis=1)
    np.testing.assert_allclose(swarm_command(local, apart), swarm_command(plain, apart),
                               atol=1e-12)


def _reference_velocity(law: FlockLaw, states: np.ndarray) -> np.ndarray:
    n = states.shape[0]
    return spaced_terms(law, states, np.broadcast_to(states[None], (n, n, 4)),
                        ~np.eye(n, dtype=bool)).reference[:, 2:]


BRAKE = {"spaced.strain_brake": 2.0}
NO_BRAKE = {"spaced.strain_brake": 0.0}  # (the default is 2.0: "plain" means off)


def test_spaced_strain_brake_brakes_a_lattice_expanding_on_at_its_spacing() -> None:
    # a lattice at d expanding uniformly (v = 0.05 x): its neighbourhoods' spacing no longer
    # calls for the expansion, so an interior agent's reference velocity is braked toward
    # rest; the centre (its neighbours' mean velocity 0) is not
    positions = lattice(2)
    states = np.concatenate([positions, 0.05 * positions], axis=1)
    plain = _reference_velocity(law_for("spaced", **NO_BRAKE), states)
    braked = _reference_velocity(law_for("spaced", **BRAKE), states)
    centre = int(np.argmin(np.linalg.norm(positions, axis=1)))
    interior = [i for i in range(len(positions)) if 0.5 * D < np.linalg.norm(positions[i])
                < 1.5 * D]
    assert len(interior) == 6
    for i in interior:
        outward = positions[i] / np.linalg.norm(positions[i])
        assert braked[i] @ outward < plain[i] @ outward - 0.01
    np.testing.assert_allclose(braked[centre], plain[centre], atol=1e-12)


def test_spaced_strain_brake_leaves_a_compressed_expansion_undamped() -> None:
    # the same expansion at 0.9 d: every agent is pushed by two or more neighbours, so none
    # is braked and none is damped toward rest by the anchor (its reference is its own
    # velocity plus the consensus: exactly the anchor's term more than without the key)
    positions = lattice(2, 0.9 * D)
    states = np.concatenate([positions, 0.05 * positions], axis=1)
    plain_law = law_for("spaced", **NO_BRAKE)
    plain = _reference_velocity(plain_law, states)
    free = _reference_velocity(law_for("spaced", **BRAKE), states)
    cfg = plain_law.spaced
    np.testing.assert_allclose(free - plain, cfg.anchor / cfg.coordination * states[:, 2:],
                               atol=1e-12)


def test_spaced_strain_brake_keeps_the_damping_of_a_single_close_pair() -> None:
    # one pushing neighbour is a close pair of a small flock, not a dense start: the pair
    # coasting together keeps the anchor's damping toward rest, as without the key
    states = at_rest(np.array([[0.0, 0.0], [0.9 * D, 0.0]]), (1.0, 0.5))
    plain = _reference_velocity(law_for("spaced", **NO_BRAKE), states)
    np.testing.assert_array_equal(_reference_velocity(law_for("spaced", **BRAKE), states),
                                  plain)


def test_spaced_strain_brake_does_nothing_with_a_destination() -> None:
    # navigation: the anchor is the destination's drive, kept; the terms are those without
    # the key, bit for bit, pushed or coasting
    goal = {"flock.destination": [200.0, 0.0]}
    for spacing in (0.9 * D, D):
        positions = lattice(2, spacing)
        states = np.concatenate([positions, 0.05 * positions], axis=1)
        np.testing.assert_array_equal(
            _reference_velocity(law_for("spaced", **goal, **BRAKE), states),
            _reference_velocity(law_for("spaced", **goal, **NO_BRAKE), states))


def test_spaced_strain_brake_spares_an_agent_moving_against_still_neighbours() -> None:
    # relative motion is the springs' and the consensus's: an agent moving among neighbours
    # at rest (its neighbourhood's strain rate 0 by symmetry, their mean velocity 0) gets
    # the reference it gets without the key
    states = at_rest(lattice(1))
    centre = int(np.argmin(np.linalg.norm(states[:, :2], axis=1)))
    states[centre, 2:] = [0.8, -0.3]
    plain = _reference_velocity(law_for("spaced", **NO_BRAKE), states)
    braked = _reference_velocity(law_for("spaced", **BRAKE), states)
    np.testing.assert_allclose(braked[centre], plain[centre], atol=1e-12)


def test_spaced_strain_brake_takes_an_agent_without_neighbour_slots() -> None:
    # a lone agent's law call has no neighbour slots at all (Q = 0): no close slot, nothing
    # to brake, the reference without the key (it raised on the empty minimum)
    own = np.array([[3.0, -2.0, 0.4, 0.1]])
    none = np.zeros((1, 0, 4))
    braked = spaced_terms(law_for("spaced", **BRAKE), own, none, np.zeros((1, 0), bool))
    plain = spaced_terms(law_for("spaced", **NO_BRAKE), own, none, np.zeros((1, 0), bool))
    assert np.all(np.isfinite(braked.reference))
    np.testing.assert_array_equal(braked.reference, plain.reference)


def test_spaced_pushes_apart_when_close_and_pulls_when_stretched() -> None:
    law = law_for("spaced", **{"spaced.pull_tolerance": 0.0})
    close = swarm_command(law, at_rest(np.array([[0.0, 0.0], [0.7 * D, 0.0]])))
    stretched = swarm_command(law, at_rest(np.array([[0.0, 0.0], [1.2 * D, 0.0]])))
    assert close[0, 0] < 0.0 < close[1, 0]
    assert stretched[0, 0] > 0.0 > stretched[1, 0]
    np.testing.assert_allclose(close[:, 1], 0.0, atol=1e-12)


def test_spaced_approach_draws_the_lone_agent_and_the_front_only() -> None:
    law = law_for("spaced")
    # a lone agent 50 m east of a lattice patch is drawn toward it, and the patch's
    # eastmost agent toward the lone one; every other agent reaches it through those
    patch = lattice(1)
    states = at_rest(np.vstack([patch, [[50.0, 0.0]]]))
    n = states.shape[0]
    terms = spaced_terms(law, states, np.broadcast_to(states[None], (n, n, 4)),
                         ~np.eye(n, dtype=bool))
    front = int(np.argmax(patch[:, 0]))
    assert terms.approach[-1, 0] < -1.0
    assert terms.approach[front, 0] > 1.0
    others = [i for i in range(len(patch)) if i != front]
    np.testing.assert_allclose(terms.approach[others], 0.0, atol=1e-12)


def test_spaced_approach_follows_the_drawing_agents_velocity() -> None:
    # spaced.arrival_gain > 0: the approach is relative to the agents it is drawn to, so a
    # lone agent behind a moving patch closes in along the patch's motion, and with the
    # approach in full charge of its reference (weights summing to at least 1)
    law = law_for("spaced", **ARRIVAL)
    patch = lattice(1)
    rest = at_rest(np.vstack([patch, [[50.0, 0.0]]]))
    moving = at_rest(np.vstack([patch, [[50.0, 0.0]]]), (0.0, 2.0))
    n = rest.shape[0]
    valid = ~np.eye(n, dtype=bool)
    still = spaced_terms(law, rest, np.broadcast_to(rest[None], (n, n, 4)), valid)
    follow = spaced_terms(law, moving, np.broadcast_to(moving[None], (n, n, 4)), valid)
    assert still.approach_weight[-1].sum() >= 1.0
    np.testing.assert_allclose(follow.approach[-1], still.approach[-1] + [0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(follow.reference[-1, 2:], follow.approach[-1], atol=1e-12)
    # the absolute approach (arrival_gain 0) ignores the patch's velocity
    old = law_for("spaced", **{"spaced.arrival_gain": 0.0})
    absolute = spaced_terms(old, moving, np.broadcast_to(moving[None], (n, n, 4)), valid)
    assert absolute.approach[-1, 1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(("gap", "faded"), [(1.35, True), (1.45, False)])
def test_spaced_approach_brakes_linearly_onto_the_spacing(gap: float, faded: bool) -> None:
    # within the braking curve, the approach speed is arrival_gain x (distance - d), times
    # the approach weight (the faded shell and membership; in full beyond the member
    # radius, 1.4 d): no quadratic creep at the edge
    law = law_for("spaced", **ARRIVAL)
    states = at_rest(np.array([[0.0, 0.0], [gap * D, 0.0]]))
    terms = spaced_terms(law, states, np.broadcast_to(states[None], (2, 2, 4)),
                         ~np.eye(2, dtype=bool))
    weight = terms.approach_weight[0, 1]
    assert 0.0 < weight < 1.0 if faded else weight == pytest.approx(1.0)
    expected = weight * law.spaced.arrival_gain * (gap - 1.0) * D
    np.testing.assert_allclose(terms.approach[0], [expected, 0.0], rtol=1e-9)


@pytest.mark.parametrize(("radius", "fade", "gap", "expected"), [
    (1.6, 0.5, 1.05, 0.0), (1.6, 0.5, 1.35, 0.5),
    (1.6, 0.5, 1.2, 0.5 - 0.5 * math.cos(0.2 * math.pi)),
    (1.3, 0.2, 1.05, 0.0), (1.3, 0.2, 1.2, 0.5), (1.3, 0.2, 1.3, 1.0),
])
def test_spaced_membership_fades_over_member_fade_below_member_radius(
        radius: float, fade: float, gap: float, expected: float) -> None:
    # agent 0's one neighbour (east, at gap x d) makes it a member with the weight of a
    # cosine from member_radius - member_fade (1) to member_radius (0); a member is not
    # drawn toward a near agent that nothing covers (north, 1.7 d: beyond the member
    # radius, inside 0.7 c), so the approach weight of that slot is 1 - membership
    law = law_for("spaced", **{"spaced.member_radius": radius, "spaced.member_fade": fade})
    states = at_rest(np.array([[0.0, 0.0], [gap * D, 0.0], [0.0, 1.7 * D]]))
    terms = spaced_terms(law, states, np.broadcast_to(states[None], (3, 3, 4)),
                         ~np.eye(3, dtype=bool))
    assert terms.approach_weight[0, 2] == pytest.approx(expected, abs=1e-12)


def test_spaced_lone_agent_joins_a_patch_and_settles_with_the_filter() -> None:
    # a small case of the braking approach: an agent 45 m off a 7-patch lands on the
    # spacing, and the flock comes to rest as one lattice without a pair below Ds
    config = load_config(None, {"swarm.n": 8, "flock.strategy": "spaced",
                                "safety.enabled": True, "sim.duration": 40.0, **ARRIVAL})
    initial = at_rest(np.vstack([lattice(1), [[45.0, 20.0]]]))
    result = simulate(config, np.arange(1, 9), initial, sampled=True)
    metrics = compute_metrics(result.times, result.states, dim=2, d=D, c=30.0,
                              destination=None, strategy="spaced", seed=None)
    assert metrics.components == 1
    assert metrics.min_separation is not None
    assert metrics.min_separation >= config.safety.safety_distance(config.flock)
    assert metrics.spacing_ratio == pytest.approx(1.0, abs=0.1)
    assert metrics.velocity_mismatch < 0.05
    assert metrics.convergence_time is not None


def test_spaced_line_of_three_has_no_approach() -> None:
    # the far end (2 d away) is reached through the middle agent: covered
    law = law_for("spaced")
    states = at_rest(np.array([[0.0, 0.0], [D, 0.0], [2 * D, 0.0]]))
    terms = spaced_terms(law, states, np.broadcast_to(states[None], (3, 3, 4)),
                         ~np.eye(3, dtype=bool))
    np.testing.assert_allclose(terms.approach, 0.0, atol=1e-12)
    np.testing.assert_allclose(swarm_command(law, states), 0.0, atol=1e-9)


def test_spaced_lone_agent_brakes_and_navigates_to_the_destination() -> None:
    law = law_for("spaced")
    own = np.array([5.0, -3.0, 2.0, 1.0])
    command = agent_command(law, own, np.empty((0, 4)))
    assert command @ own[2:] < 0.0
    nav = law_for("spaced", **{"flock.destination": [100.0, 0.0]})
    assert agent_command(nav, np.zeros(4), np.empty((0, 4)))[0] > 1.0


def test_spaced_pair_converges_to_d_with_the_filter() -> None:
    config = load_config(None, {"swarm.n": 2, "flock.strategy": "spaced", "safety.enabled": True,
                                "sim.duration": 40.0})
    initial = np.array([[0.0, 0.0, 0.0, 0.0], [40.0, 10.0, 0.0, 0.0]])
    result = simulate(config, np.array([1, 2]), initial)
    final = result.states[-1]
    # at rest at d, or stretched inside the springs' dead zone (spaced.pull_tolerance)
    gap = np.linalg.norm(final[1, :2] - final[0, :2])
    tolerance = config.spaced.pull_tolerance * config.spaced.coordination * D
    assert D - 0.1 <= gap <= D + tolerance
    assert np.linalg.norm(final[:, 2:]) < 0.05


def test_spaced_flock_navigates_with_its_spacing() -> None:
    # each agent by its own centroid estimate, as the live agent (no consensus)
    config = load_config(None, {"swarm.n": 7, "flock.strategy": "spaced", "sim.duration": 40.0,
                                "flock.destination": [40.0, 40.0],
                                "spaced.consensus_rate": 0.0})
    initial = at_rest(lattice(1) + np.array([-10.0, 0.0]))
    result = simulate(config, np.arange(1, 8), initial, sampled=True)
    metrics = compute_metrics(result.times, result.states, dim=2, d=D, c=30.0,
                              destination=np.array([40.0, 40.0]), strategy="spaced", seed=None)
    # the navigation pull stops within spaced.goal_tolerance (d) of the destination
    assert metrics.navigation_error is not None
    assert metrics.navigation_error < config.spaced.goal_tolerance * D
    assert metrics.spacing_ratio == pytest.approx(1.0, abs=0.05)
    assert metrics.components == 1 and metrics.velocity_mismatch < 0.05


def test_sigma_norm_bump_and_action_functions() -> None:
    assert float(sigma_norm(0.0, 0.1)) == 0.0
    assert float(sigma_norm(10.0, 0.1)) == pytest.approx((math.sqrt(11.0) - 1.0) / 0.1)
    np.testing.assert_allclose(bump(np.array([0.0, 0.1, 0.2, 0.6, 1.0, 1.5]), 0.2),
                               [1.0, 1.0, 1.0, 0.5, 0.0, 0.0], atol=1e-12)
    assert float(phi(0.0, 5.0, 5.0)) == 0.0  # a = b: no action at the lattice distance
    r_a, d_a = float(sigma_norm(1.2 * D, 0.1)), float(sigma_norm(D, 0.1))
    kwargs = {"r_alpha": r_a, "d_alpha": d_a, "a": 5.0, "b": 5.0, "h": 0.2}
    assert float(phi_alpha(d_a, **kwargs)) == pytest.approx(0.0, abs=1e-12)
    assert float(phi_alpha(0.5 * d_a, **kwargs)) < 0.0 < float(phi_alpha(1.1 * d_a, **kwargs))
    assert float(phi_alpha(1.01 * r_a, **kwargs)) == 0.0


def test_olfati_saber_algorithm_2_only_with_a_destination() -> None:
    own = np.array([[10.0, 0.0, 0.0, 0.0]])
    empty = np.zeros((1, 0, 4))
    none = np.zeros((1, 0), dtype=bool)
    alg1 = law_for("olfati-saber")
    alg2 = law_for("olfati-saber", **{"flock.destination": [0.0, 0.0]})
    forced1 = law_for("olfati-saber", **{"flock.destination": [0.0, 0.0],
                                         "olfati_saber.gamma_agent": "off"})
    strategy = get_strategy("olfati-saber")
    np.testing.assert_allclose(strategy(alg1, own, empty, none), 0.0)
    np.testing.assert_allclose(strategy(forced1, own, empty, none), 0.0)
    np.testing.assert_allclose(strategy(alg2, own, empty, none), [[-0.2 * 10.0, 0.0]])
    at_goal = np.array([[0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(strategy(alg2, at_goal, empty, none), 0.0)


@pytest.mark.parametrize(("key", "value"), [
    ("spaced.shell_full", 1.4), ("spaced.shell", 1.8), ("spaced.approach_speed", 0.0),
    ("spaced.embedded_approach_speed", -1.0),
    ("spaced.approach_ramp", -1.0), ("spaced.anchor", 0.0), ("spaced.goal_ramp", "inf"),
    ("spaced.coordination", 0.0), ("spaced.shift_limit", -0.1), ("spaced.pull", 1.0),
    ("spaced.arrival_gain", -0.5), ("spaced.arrival_gain", "nan"),
    ("spaced.member_fade", 0.0), ("spaced.member_fade", "inf"),
    ("spaced.local_anchor", -1.0), ("spaced.local_anchor", "nan"),
    ("spaced.link_radius", -1.0), ("spaced.link_radius", "inf"),
    ("spaced.strain_brake", -1.0), ("spaced.strain_brake", "nan"),
    ("olfati_saber.a", 6.0), ("olfati_saber.h", 1.0), ("olfati_saber.r_ratio", 1.0),
    ("olfati_saber.epsilon", 0.0), ("olfati_saber.gamma_agent", "always"),
    ("olfati_saber.c1", -1.0),
])
def test_bad_strategy_values_are_rejected(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, {key: value})
    assert info.value.key.split(".")[0] == key.split(".")[0]


def test_spaced_leaves_a_pull_within_its_tolerance_but_never_a_push() -> None:
    law = law_for("spaced")  # pull_tolerance 0.05 d: a shift of 0.6 m is not acted on
    stretched = swarm_command(law, at_rest(np.array([[0.0, 0.0], [1.08 * D, 0.0]])))
    close = swarm_command(law, at_rest(np.array([[0.0, 0.0], [0.97 * D, 0.0]])))
    np.testing.assert_allclose(stretched, 0.0, atol=1e-12)
    assert close[0, 0] < 0.0 < close[1, 0]
    # beyond shell_full (1.1 d) the faded spring pulls in full: a stretched flock contracts
    far = swarm_command(law, at_rest(np.array([[0.0, 0.0], [1.2 * D, 0.0]])))
    assert far[0, 0] > 0.0 > far[1, 0]


def test_spaced_alone_goes_to_its_destination_inside_the_goal_tolerance() -> None:
    # holding or climbing (the agent's hold law: no neighbours) an agent's estimate is its
    # own position: the tolerance for neighbours' estimates must not stop it short
    law = law_for("spaced", **{"flock.destination": [5.0, 0.0]})
    alone = agent_command(law, np.array([0.0, 0.0, 0.0, 0.0]), np.zeros((0, 4)))
    assert alone[0] > 0.1 and abs(alone[1]) < 1e-9
    # in a flock (a neighbour in full sight) the same 5 m, inside 1 d, pulls nothing
    pair = agent_command(law, np.array([0.0, 0.0, 0.0, 0.0]),
                         np.array([[0.0, D, 0.0, 0.0]]))
    assert abs(pair[0]) < 1e-9


def bay(gap: float) -> np.ndarray:
    """Agent 0 with one neighbour at ``gap`` d south, and agent 6 about 2.2 d east of it
    across a bay: no near neighbour of agent 0 covers agent 6, but a chain of links of
    1.0-1.02 d round the bay joins them."""
    return np.array([[0.0, 0.0], [0.0, -gap], [0.0, -gap - 1.0], [1.0, -gap - 1.0],
                     [2.0, -gap - 1.0], [2.2, -gap], [2.2, 1.0 - gap]]) * D


OFF = {"spaced.link_radius": 0.0}


def bay_terms(positions: np.ndarray, copied: bool = False, **overrides: object):
    states = at_rest(positions)
    n = states.shape[0]
    others = np.broadcast_to(states[None], (n, n, 4))
    return spaced_terms(law_for("spaced", **overrides), states,
                        np.array(others) if copied else others, ~np.eye(n, dtype=bool))


@pytest.mark.parametrize(("gap", "radius"), [(1.0, 1.5), (1.45, 1.7)])
def test_spaced_link_radius_stops_an_agent_being_drawn_across_its_own_bay(
        gap: float, radius: float) -> None:
    # link_radius 0 (off): agent 0, a member (its neighbour at d) or not (at
    # 1.45 d, in a hole), is drawn east toward the far side of the bay; with the radius,
    # agent 6 is joined to it through the chain, so it is not, and the neighbour, one link
    # away, draws it as before
    plain = bay_terms(bay(gap), **OFF)
    linked = bay_terms(bay(gap), **{"spaced.link_radius": radius})
    assert plain.approach_weight[0, 6] > 0.3
    assert plain.approach[0, 0] > 0.1
    assert linked.approach_weight[0, 6] == 0.0
    np.testing.assert_array_equal(np.delete(linked.approach_weight[0], 6),
                                  np.delete(plain.approach_weight[0], 6))
    if gap < 1.1:  # a member with nothing else to approach
        np.testing.assert_allclose(linked.approach[0], 0.0, atol=1e-12)
    else:  # a non-member drawn only south, by its neighbour
        assert linked.approach[0, 1] < -0.1
        assert linked.approach[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_spaced_link_radius_fades_with_the_agents_own_first_link() -> None:
    # the first link at 1.45 d, between link_radius - 0.2 d (full) and link_radius 1.5 d
    # (none): the far side of the bay draws with a weight between none and the default's,
    # the cosine of the first link's weight
    plain = bay_terms(bay(1.45), **OFF).approach_weight[0, 6]
    linked = bay_terms(bay(1.45), **{"spaced.link_radius": 1.5}).approach_weight[0, 6]
    joined = 0.5 + 0.5 * math.cos(math.pi * 0.15 / 0.2)
    assert linked == pytest.approx(plain * (1.0 - joined), rel=1e-9)
    assert 0.0 < linked < plain


def test_spaced_link_radius_still_draws_a_member_toward_another_flock() -> None:
    # without the link at (2.2, -1) d, agent 6 is 2.0 d from the chain's end: a separate
    # flock at link_radius 1.5 d, drawn exactly as without the key
    broken = np.delete(bay(1.0), 5, axis=0)
    plain, linked = bay_terms(broken, **OFF), bay_terms(broken, **{"spaced.link_radius": 1.5})
    assert plain.approach_weight[0, 5] > 0.3
    np.testing.assert_array_equal(linked.approach_weight, plain.approach_weight)
    np.testing.assert_array_equal(linked.reference, plain.reference)


def test_spaced_link_radius_is_the_same_for_shared_and_per_agent_slots() -> None:
    # a broadcast swarm's slots (one link matrix) and a batch's own copies (one per agent)
    shared = bay_terms(bay(1.45), **{"spaced.link_radius": 1.5})
    copied = bay_terms(bay(1.45), copied=True, **{"spaced.link_radius": 1.5})
    np.testing.assert_array_equal(shared.reference, copied.reference)


def test_spaced_link_radius_acts_only_through_chains() -> None:
    # a radius below every distance joins nothing: the terms of a random start are those of
    # link_radius 0 (off), bit for bit
    rng = np.random.default_rng(3)
    states = at_rest(rng.uniform(-60.0, 60.0, (30, 2)))
    others = np.broadcast_to(states[None], (30, 30, 4))
    valid = ~np.eye(30, dtype=bool)
    off = spaced_terms(law_for("spaced", **OFF), states, others, valid)
    tiny = spaced_terms(law_for("spaced", **{"spaced.link_radius": 0.01}), states, others,
                        valid)
    np.testing.assert_array_equal(tiny.reference, off.reference)
