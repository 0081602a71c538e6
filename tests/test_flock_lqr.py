"""The LQR gain of the double integrator (paper, eqs. 4-7)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from swarm_bridge.flock.lqr import double_integrator, lqr_gain


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("q_scale", [1.0, 4.0])
def test_gain_solves_riccati_and_agrees_with_scipy(dim: int, q_scale: float) -> None:
    A, B = double_integrator(dim)
    Q = q_scale * np.diag(np.arange(1.0, 2 * dim + 1))
    R = 0.5 * np.eye(dim)
    K = lqr_gain(Q, R, dim)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    residual = A.T @ P + P @ A + Q - P @ B @ np.linalg.solve(R, B.T) @ P
    assert np.max(np.abs(residual)) < 1e-9 * max(1.0, np.max(np.abs(P)))
    np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ P), rtol=1e-9, atol=1e-12)
    closed_loop = np.linalg.eigvals(A - B @ K)
    assert np.all(closed_loop.real < 0.0)


def test_identity_weights_give_the_known_gain() -> None:
    # For Q = I, R = I per axis: k_p = 1, k_v = sqrt(3).
    K = lqr_gain(np.eye(4), np.eye(2), 2)
    np.testing.assert_allclose(K, [[1, 0, np.sqrt(3), 0], [0, 1, 0, np.sqrt(3)]], atol=1e-12)


def test_wrong_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="Q must be 4x4"):
        lqr_gain(np.eye(6), np.eye(2), 2)
    with pytest.raises(ValueError, match="R must be 3x3"):
        lqr_gain(np.eye(6), np.eye(2), 3)
    with pytest.raises(ValueError, match="dim must be 2 or 3"):
        double_integrator(4)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize(("q_scale", "r_scale"), [(1.0, 1.0), (4.0, 0.5), (0.3, 2.0)])
def test_gain_agrees_with_scipys_riccati_solution(dim: int, q_scale: float,
                                                  r_scale: float) -> None:
    A, B = double_integrator(dim)
    Q = q_scale * np.diag(np.arange(1.0, 2 * dim + 1))
    R = r_scale * np.eye(dim)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    expected = np.linalg.solve(R, B.T @ P)
    np.testing.assert_allclose(lqr_gain(Q, R, dim), expected, rtol=1e-12, atol=1e-14)
