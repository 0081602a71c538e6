"""LQR gains for the double-integrator vehicle model (paper, eqs. 2 and 4-7)."""

from __future__ import annotations

import numpy as np

from swarm_bridge.flock.gain_cache import gain_key, read_gain, write_gain


def double_integrator(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """State-space matrices of one vehicle, ``x = [p; v]`` in R^(2 dim).

    Returns ``A = [[0, I], [0, 0]]`` and ``B = [[0], [I]]`` (paper, eq. 2).
    """
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    eye = np.eye(dim)
    zero = np.zeros((dim, dim))
    A = np.block([[zero, eye], [zero, zero]])
    B = np.vstack([zero, eye])
    return A, B


def lqr_gain(Q: np.ndarray, R: np.ndarray, dim: int) -> np.ndarray:
    """The LQR gain ``K = R^-1 B^T P`` of the double integrator (paper, eqs. 6-7).

    P is the stabilising solution of the continuous algebraic Riccati equation, from
    python-control's ``control.lqr`` (the project's choice of control library; the tests
    check it against scipy's Riccati solver). A gain computed before with the same
    matrices and python-control version is read from the disk cache
    (:mod:`.gain_cache`) instead, without importing python-control.

    Parameters
    ----------
    Q : (2 dim, 2 dim) symmetric positive definite state weight.
    R : (dim, dim) symmetric positive definite input weight.
    dim : flock dimension f.

    Returns
    -------
    K : (dim, 2 dim) gain; ``u = -K x`` in m/s^2 for x in (m, m/s).
    """
    A, B = double_integrator(dim)
    Q = np.array(Q, dtype=float, ndmin=2)
    R = np.array(R, dtype=float, ndmin=2)
    if Q.shape != (2 * dim, 2 * dim):
        raise ValueError(f"Q must be {2 * dim}x{2 * dim}, got {Q.shape}")
    if R.shape != (dim, dim):
        raise ValueError(f"R must be {dim}x{dim}, got {R.shape}")
    key = gain_key(A, B, Q, R)
    cached = read_gain(key, (dim, 2 * dim))
    if cached is not None:
        return cached
    import control  # only on a cache miss: the import costs about 2 CPU-s

    K, _, _ = control.lqr(A, B, Q, R)
    gain = np.asarray(K, dtype=float)
    write_gain(key, gain)
    return gain
