"""The exact planar QP path against Clarabel, the filter's solver of record."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.flock.planar_qp import planar_qp
from swarm_bridge.flock.safety import (
    INFEASIBLE,
    SafetyFilter,
    _solve_stacked,
    finite_rows,
    polygon_bound,
    stacked_qp,
)

NORMALS, OFFSETS, _ = polygon_bound(2, 5.0, 16)


def clarabel(G: np.ndarray, h: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray,
                                                                        np.ndarray]:
    """Clarabel's commands (K, 2) and slacks (K,) of the filter's stacked QP."""
    x = _solve_stacked("clarabel", *stacked_qp(G, h, NORMALS, OFFSETS, nominal))
    assert x is not None
    blocks = x.reshape(nominal.shape[0], 3)
    return blocks[:, :2], blocks[:, 2]


def with_bound(G: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    G_k, h_k = finite_rows(G, h)
    K = G.shape[0]
    return (np.concatenate([G_k, np.broadcast_to(NORMALS, (K, *NORMALS.shape))], axis=1),
            np.concatenate([h_k, np.broadcast_to(OFFSETS, (K, OFFSETS.size))], axis=1))


def random_rows(rng: np.random.Generator, k: int, rows: int,
                low: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    angle = rng.uniform(0.0, 2.0 * np.pi, (k, rows))
    G = np.stack([np.cos(angle), np.sin(angle)], axis=2)
    h = rng.uniform(low, 6.0, (k, rows))
    h[rng.random((k, rows)) < 0.3] = np.inf  # rows the filter dropped
    heading = rng.uniform(0.0, 2.0 * np.pi, k)
    nominal = rng.uniform(0.0, 5.0, (k, 1)) * np.stack([np.cos(heading), np.sin(heading)], 1)
    return G, h, nominal


@settings(deadline=None, max_examples=300)
@given(seed=st.integers(0, 2**31), k=st.integers(1, 8), rows=st.integers(1, 14),
       low=st.floats(-4.0, 2.0))
def test_certified_optimum_is_clarabels(seed: int, k: int, rows: int, low: float) -> None:
    G, h, nominal = random_rows(np.random.default_rng(seed), k, rows, low)
    G_b, h_b = with_bound(G, h)
    u, solved = planar_qp(G_b, h_b, nominal)
    expected, slack = clarabel(G, h, nominal)
    # certified: the QP was feasible, the point is feasible and at least as good as
    # clarabel's, which is an interior point (up to 1e-3 inside a row near u: its
    # accuracy); for the strongly convex objective any feasible c has |c - u*|^2 <=
    # cost(c) - cost(u*), so clarabel's point lies within its own cost gap of u
    assert np.all(slack[solved] <= INFEASIBLE)
    worst = np.max(np.einsum("kcf,kf->kc", G_b, u) - h_b, axis=1)
    assert np.all(worst[solved] <= 1e-9)
    cost = np.sum((u - nominal) ** 2, axis=1)
    gap = np.sum((expected - nominal) ** 2, axis=1) - cost
    assert np.all(gap[solved] >= -1e-9)
    assert np.all(np.sum((u - expected) ** 2, axis=1)[solved] <= gap[solved] + 1e-7)
    # not certified: infeasible, clarabel's relaxation needed a slack
    assert np.all(slack[~solved] > 1e-7)
    np.testing.assert_array_equal(u[~solved], nominal[~solved])


def test_a_feasible_qp_is_certified_on_an_edge_and_at_a_vertex() -> None:
    G = np.array([[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 0.0]]])
    h = np.array([[1.0, 1.0], [-1.0, 1.0]])
    nominal = np.array([[3.0, 4.0], [0.0, 0.5]])
    u, solved = planar_qp(*with_bound(G, h), nominal)
    assert solved.all()
    np.testing.assert_allclose(u, [[1.0, 1.0], [-1.0, 0.5]], atol=1e-12)


def test_the_filter_solves_planar_qps_without_the_solver() -> None:
    safety = SafetyFilter(dim=2, distance=6.0, max_accel=5.0)
    own = np.array([[0.0, 0.0, 0.0, 0.0]])
    others = np.array([[[8.0, 0.0, -2.0, 0.0]]])  # closing head-on
    command = safety(own, others, np.ones((1, 1), dtype=bool), np.array([[5.0, 0.0]]))
    assert safety.stats.modified == 1 and safety.stats.exact == 1 and safety.stats.solves == 0
    G, h = safety.constraints(own, others, np.ones((1, 1), dtype=bool))
    expected, _ = clarabel(G, h, np.array([[5.0, 0.0]]))
    np.testing.assert_allclose(command, expected, atol=1e-6)
