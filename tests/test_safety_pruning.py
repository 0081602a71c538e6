"""The safety filter computes only the pairwise rows that can bind (``pair_reach``)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.flock.safety import MIN_GAP, SafetyFilter, pair_reach


def oracle_pair_rows(safety: SafetyFilter, own: np.ndarray, others: np.ndarray,
                     valid: np.ndarray) -> np.ndarray:
    """Every pairwise row's h (M, Q) from the formula of the module doc, no pruning, inf
    where a row does not apply or is implied by the bound (h >= a)."""
    f = safety.dim
    both = 2.0 * safety.alpha
    dp = own[:, None, :f] - others[..., :f]
    dv = own[:, None, f:] - others[..., f:]
    rho = np.linalg.norm(dp, axis=2)
    usable = valid & (rho > 0.0)
    rho_safe = np.where(usable, rho, 1.0)
    s = np.einsum("mqf,mqf->mq", dp, dv) / rho_safe
    root = np.sqrt(2.0 * both * np.maximum(rho - safety.distance - safety.margin, MIN_GAP))
    tangential = np.maximum(np.einsum("mqf,mqf->mq", dv, dv) - s**2, 0.0) / rho_safe
    rhs = safety.gamma * (root + s) ** 3 + both * s / root + tangential
    h = np.where(rhs >= 0.0, 0.5 * rhs, rhs)
    return np.where(usable & (h < safety.max_accel), h, np.inf)


@settings(deadline=None, max_examples=300)
@given(rho=st.floats(0.01, 300.0), speed=st.floats(0.0, 40.0),
       angle=st.floats(0.0, 2.0 * np.pi), gamma=st.floats(1e-3, 1.0),
       accel=st.floats(0.5, 20.0), margin=st.floats(0.0, 2.0))
def test_a_pair_beyond_the_reach_never_binds(rho: float, speed: float, angle: float,
                                             gamma: float, accel: float,
                                             margin: float) -> None:
    safety = SafetyFilter(dim=2, distance=6.0, max_accel=accel, gamma=gamma, margin=margin)
    reach = float(pair_reach(np.array(speed), 6.0 + margin, 2.0 * safety.alpha, gamma, accel))
    own = np.zeros((1, 4))
    # the neighbour at rho (beyond the reach if rho is below it), moving at speed in any
    # direction: head-on closing is the worst case of the bound
    far = max(rho, reach)
    others = np.array([[[far, 0.0, speed * np.cos(angle), speed * np.sin(angle)]]])
    assert oracle_pair_rows(safety, own, others, np.ones((1, 1), dtype=bool))[0, 0] == np.inf


@settings(deadline=None, max_examples=60)
@given(seed=st.integers(0, 2**31), m=st.integers(1, 6), q=st.integers(1, 40),
       spread=st.floats(5.0, 120.0), speed=st.floats(0.0, 15.0))
def test_pruned_rows_equal_every_row_computed(seed: int, m: int, q: int, spread: float,
                                              speed: float) -> None:
    rng = np.random.default_rng(seed)
    safety = SafetyFilter(dim=2, distance=6.0, max_accel=5.0, speed_limit=10.0)
    own = np.concatenate([rng.uniform(-spread, spread, (m, 2)),
                          rng.uniform(-speed, speed, (m, 2))], axis=1)
    others = np.concatenate([rng.uniform(-spread, spread, (m, q, 2)),
                             rng.uniform(-speed, speed, (m, q, 2))], axis=2)
    others[:, 0, :2] = own[:, :2]  # a coincident slot: no row
    valid = rng.random((m, q)) < 0.8
    G, h = safety.constraints(own, others, valid)
    expected = oracle_pair_rows(safety, own, others, valid)
    np.testing.assert_array_equal(np.isinf(h[:, :q]), np.isinf(expected))
    finite = np.isfinite(expected)
    np.testing.assert_allclose(h[:, :q][finite], expected[finite], rtol=1e-9, atol=1e-9)
    dp = others[..., :2] - own[:, None, :2]
    unit = dp / np.maximum(np.linalg.norm(dp, axis=2, keepdims=True), 1e-300)
    np.testing.assert_allclose(G[:, :q][finite], unit[finite], rtol=1e-12, atol=1e-12)
