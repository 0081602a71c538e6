"""The LQR gain of the double integrator (paper, eqs. 4-7) and its disk cache."""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from swarm_bridge.flock.gain_cache import gain_key
from swarm_bridge.flock.lqr import double_integrator, lqr_gain


@pytest.fixture(autouse=True)
def _empty_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test starts from an empty gain cache: the gains checked here are computed."""
    monkeypatch.setenv("SWARM_BRIDGE_CACHE", str(tmp_path))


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


def _gain_in_subprocess(cache: Path) -> tuple[list[list[float]], bool]:
    """The identity-weight gain computed in a fresh interpreter with ``cache`` as the cache
    directory, and whether that interpreter imported python-control."""
    script = ("import json, sys, numpy as np\n"
              "from swarm_bridge.flock.lqr import lqr_gain\n"
              "K = lqr_gain(np.eye(4), np.eye(2), 2)\n"
              "print(json.dumps([K.tolist(), 'control' in sys.modules]))\n")
    env = {**os.environ, "SWARM_BRIDGE_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-c", script], env=env, check=True,
                         capture_output=True, text=True, timeout=120).stdout
    gain, imported = json.loads(out)
    return gain, imported


def test_a_cached_gain_is_read_without_importing_python_control(tmp_path: Path) -> None:
    first, imported_first = _gain_in_subprocess(tmp_path)
    second, imported_second = _gain_in_subprocess(tmp_path)
    assert imported_first and not imported_second
    assert first == second  # bit for bit: JSON of the same float64 values
    assert len(list(tmp_path.glob("lqr-*.npy"))) == 1


@pytest.mark.parametrize("entry", [b"garbage", "wrong shape", "not finite"])
def test_a_malformed_cache_entry_is_recomputed_and_replaced(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, entry: bytes | str) -> None:
    monkeypatch.setenv("SWARM_BRIDGE_CACHE", str(tmp_path))
    expected = lqr_gain(np.eye(4), np.eye(2), 2)
    (path,) = tmp_path.glob("lqr-*.npy")
    if entry == "wrong shape":
        np.save(path, np.ones((3, 3)))
    elif entry == "not finite":
        np.save(path, np.full((2, 4), np.nan))
    else:
        path.write_bytes(entry)
    assert np.array_equal(lqr_gain(np.eye(4), np.eye(2), 2), expected)
    assert np.array_equal(np.load(path), expected)


def test_an_unwritable_cache_still_gives_the_gain(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("SWARM_BRIDGE_CACHE", str(blocker / "cache"))
    K = lqr_gain(np.eye(4), np.eye(2), 2)
    np.testing.assert_allclose(K, [[1, 0, np.sqrt(3), 0], [0, 1, 0, np.sqrt(3)]], atol=1e-12)


def test_the_key_depends_on_every_weight_and_the_library_version(
        monkeypatch: pytest.MonkeyPatch) -> None:
    A, B = double_integrator(2)
    Q, R = np.eye(4), np.eye(2)
    base = gain_key(A, B, Q, R)
    nudged = Q.copy()
    nudged[3, 3] = np.nextafter(1.0, 2.0)
    assert gain_key(A, B, nudged, R) != base
    assert gain_key(A, B, Q, 2.0 * R) != base
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.0.0")
    assert gain_key(A, B, Q, R) != base
