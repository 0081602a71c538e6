"""Metrics of DESIGN section 4 on hand-made configurations with known answers."""

from __future__ import annotations

import math
from unittest.mock import patch

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components

from swarm_bridge import metrics
from swarm_bridge.metrics import (
    below_threshold,
    component_count,
    compute_metrics,
    convergence_time,
    min_separation,
    run_series,
    spacing_mean,
    velocity_mismatch,
)

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])


def test_square_of_side_ten() -> None:
    assert min_separation(SQUARE) == pytest.approx(10.0)
    assert spacing_mean(SQUARE) == pytest.approx(10.0)
    assert component_count(SQUARE, 10.5) == 1
    assert component_count(SQUARE, 10.0) == 4  # the edge needs distance strictly below c
    assert component_count(SQUARE, 14.5) == 1


def test_two_clusters_and_a_loner() -> None:
    points = np.array([[0.0, 0.0], [3.0, 0.0], [100.0, 0.0], [104.0, 0.0], [50.0, 50.0]])
    assert component_count(points, 5.0) == 3
    assert spacing_mean(points) == pytest.approx((3 + 3 + 4 + 4 + np.hypot(47, 50)) / 5)


def test_velocity_mismatch_is_the_largest_deviation_from_the_mean() -> None:
    velocities = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    assert velocity_mismatch(velocities) == pytest.approx(1.0)


def test_convergence_time_is_the_first_time_after_which_all_holds() -> None:
    times = np.arange(5.0)
    together = np.concatenate([SQUARE, np.zeros((4, 2))], axis=1)
    apart = together.copy()
    apart[0, :2] = [500.0, 500.0]
    moving = together.copy()
    moving[0, 2] = 1.0
    states = np.stack([apart, together, moving, together, together])
    assert convergence_time(times, states, 2, 15.0) == pytest.approx(3.0)
    assert convergence_time(times, np.stack([together] * 4 + [apart]), 2, 15.0) is None
    assert convergence_time(times, np.stack([together] * 5), 2, 15.0) == 0.0


def test_compute_metrics_reports_every_field() -> None:
    times = np.array([0.0, 1.0])
    start = np.concatenate([SQUARE * 3.0, np.zeros((4, 2))], axis=1)
    end = np.concatenate([SQUARE + 35.0, np.ones((4, 2))], axis=1)
    m = compute_metrics(times, np.stack([start, end]), dim=2, d=10.0, c=15.0,
                        destination=np.array([40.0, 40.0]), strategy="average", seed=7)
    assert m.n == 4 and m.seed == 7 and m.duration == 1.0
    assert m.components == 1
    assert m.min_separation == pytest.approx(10.0)
    assert m.spacing_ratio == pytest.approx(1.0)
    assert m.velocity_mismatch == pytest.approx(0.0)
    assert m.navigation_error == pytest.approx(0.0)
    assert m.convergence_time == 1.0
    assert set(m.to_json()) == {"n", "seed", "strategy", "duration", "components",
                                "min_separation", "spacing_mean", "spacing_ratio",
                                "velocity_mismatch", "convergence_time", "navigation_error",
                                "obstacle_clearance", "altitude_min", "altitude_max"}
    assert m.altitude_min is None and m.altitude_max is None  # planar: altitude held apart


def test_single_agent_has_no_separation_or_spacing() -> None:
    states = np.zeros((2, 1, 4))
    m = compute_metrics(np.array([0.0, 1.0]), states, dim=2, d=12, c=30, destination=None,
                        strategy="average", seed=None)
    assert m.min_separation is None and m.spacing_ratio is None and m.navigation_error is None
    assert m.components == 1


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 30), st.integers(1, 40), st.sampled_from([2, 3]))
def test_run_series_is_each_samples_metrics(seed: int, n: int, samples: int, dim: int) -> None:
    rng = np.random.default_rng(seed)
    # from one tight cluster to scattered agents: one and several components
    spread = rng.uniform(5.0, 120.0, (samples, 1, 1))
    states = rng.uniform(-0.5, 0.5, (samples, n, 2 * dim)) * spread
    with patch.object(metrics, "SERIES_BATCH", int(rng.integers(1, 4)) * n * n):
        series = run_series(states, dim, 15.0)  # batches of one to three samples
    for t, s in enumerate(states):
        assert series["components"][t] == component_count(s[:, :dim], 15.0)
        assert series["min_separation"][t] == min_separation(s[:, :dim])
        np.testing.assert_array_equal(series["spacing"][t], spacing_mean(s[:, :dim]))
        assert series["velocity_mismatch"][t] == velocity_mismatch(s[:, dim:])


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1e6), st.integers(-3, 3))
def test_below_threshold_compares_squares_as_their_roots(c: float, step: int) -> None:
    t = below_threshold(c)
    s = t
    for _ in range(abs(step)):
        s = float(np.nextafter(s, np.inf if step > 0 else 0.0))
    assert (math.sqrt(s) < c) == (s < t)


def test_run_series_counts_a_pair_exactly_at_c_as_apart() -> None:
    # 3-4-5 triangles: a pair exactly c = 5 m apart is not an edge (distance < c)
    states = np.zeros((1, 3, 4))
    states[0, 1, :2] = [3.0, 4.0]
    states[0, 2, :2] = [6.0, 8.0]
    assert run_series(states, 2, 5.0)["components"][0] == component_count(states[0, :, :2], 5.0)
    assert run_series(states, 2, 5.0 + 1e-12)["components"][0] == 1


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.floats(2.0, 60.0))
def test_component_count_is_scipys(seed: int, n: int, c: float) -> None:
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-60.0, 60.0, (n, 2))
    adjacency = np.linalg.norm(positions[:, None] - positions[None], axis=2) < c
    expected, _ = connected_components(csr_array(adjacency), directed=False)
    assert component_count(positions, c) == expected


def test_component_count_of_chains_and_loners() -> None:
    # a 60-agent chain at 10 m (one component, 59 hops) beside 5 loners 100 m apart
    chain = np.stack([np.arange(60) * 10.0, np.zeros(60)], axis=1)
    loners = np.stack([np.arange(5) * 100.0, np.full(5, 500.0)], axis=1)
    assert component_count(np.concatenate([chain, loners]), 15.0) == 6
