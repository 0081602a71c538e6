"""The vectorised flock functions against the reference formulas they replaced.

The reference versions below are the plain (M, Q, f) numpy formulas the package used
before its arrays became component-major (``geometry.relative``); they are kept here
as test oracles only. Sums are reordered in the fast versions, so results agree to
rounding (1e-12 relative), not bit for bit.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.flock.geometry import cosine_fade, neighbour_geometry, pairwise_distances
from swarm_bridge.flock.spaced import smoothstep, smoothstep_inplace
from swarm_bridge.flock.strategies import average, lqr_tracking


def reference_geometry(own, others, dim):
    offset = others[..., :dim] - own[:, None, :dim]
    distance = np.sqrt(np.einsum("mqf,mqf->mq", offset, offset))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(distance[..., None] > 0.0, offset / distance[..., None], 0.0)
    return offset, distance, unit


def reference_average(law, own, others, valid):
    f = law.dim
    _, distance, unit = reference_geometry(own, others, f)
    member = valid & (distance < (law.b if law.aggregation else law.c))
    shifted = others.copy()
    shifted[..., :f] -= law.d * unit
    count = member.sum(axis=1)
    total = np.einsum("mq,mqs->ms", member.astype(float),
                      np.where(member[..., None], shifted, 0.0))
    return lqr_tracking(law, own, total / np.maximum(count, 1)[:, None], count > 0)


def reference_cosine_fade(x):
    x = np.asarray(x, dtype=float)
    return np.where(x <= 0.0, 1.0, np.where(x < 1.0, 0.5 * (1.0 + np.cos(np.pi * x)), 0.0))


def reference_smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@st.composite
def batches(draw):
    """own (M, 2f), others (M, Q, 2f) and valid (M, Q), with coincident agents."""
    dim = draw(st.sampled_from([2, 3]))
    m = draw(st.integers(1, 6))
    q = draw(st.integers(1, 9))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    own = rng.uniform(-50.0, 50.0, (m, 2 * dim))
    others = rng.uniform(-50.0, 50.0, (m, q, 2 * dim))
    others[:, 0, :dim] = own[:, :dim]  # a neighbour on top of the agent: unit 0, not NaN
    valid = rng.random((m, q)) < 0.8
    return dim, own, others, valid


@settings(max_examples=60, deadline=None)
@given(batches())
def test_neighbour_geometry_is_the_reference(batch) -> None:
    dim, own, others, _ = batch
    geo = neighbour_geometry(own, others, dim)
    for fast, slow in zip(geo, reference_geometry(own, others, dim), strict=True):
        assert fast.shape == slow.shape
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)
    assert np.all(np.isfinite(geo.unit))


@settings(max_examples=60, deadline=None)
@given(batches(), st.booleans())
def test_average_is_the_reference(batch, aggregation: bool) -> None:
    dim, own, others, valid = batch
    law = config_law(load_config(None, {"swarm.dim": dim, "flock.strategy": "average",
                                        "flock.aggregation": aggregation}))
    np.testing.assert_allclose(average(law, own, others, valid),
                               reference_average(law, own, others, valid),
                               rtol=1e-10, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2.0, 3.0, allow_nan=False), min_size=1, max_size=40))
def test_cosine_fade_and_smoothstep_are_the_formulas(values: list[float]) -> None:
    x = np.array(values)
    np.testing.assert_array_equal(cosine_fade(x), reference_cosine_fade(x))
    np.testing.assert_array_equal(smoothstep(x), reference_smoothstep(x))
    np.testing.assert_array_equal(smoothstep_inplace(x.copy()), reference_smoothstep(x))


def test_cosine_fade_ends_and_non_finite_values() -> None:
    x = np.array([0.0, 1.0, -np.inf, np.inf, np.nan, 0.5])
    np.testing.assert_array_equal(cosine_fade(x), [1.0, 0.0, 1.0, 0.0, 0.0, 0.5])
    assert cosine_fade(2.0).shape == ()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([2, 3]), st.integers(1, 12))
def test_pairwise_distances_are_the_norms(seed: int, k: int, n: int) -> None:
    positions = np.random.default_rng(seed).uniform(-80.0, 80.0, (n, k))
    diff = positions[:, None, :] - positions[None, :, :]
    np.testing.assert_allclose(pairwise_distances(positions), np.linalg.norm(diff, axis=2),
                               rtol=1e-13, atol=1e-12)
