"""The compact paths of the flock math against the straightforward forms they replace.

``spaced``'s approach weights are computed at the slots beyond the shell only, with the
coverers in one or two passes, and the safety filter's activity test and QP rows use
only the rows that can bind. The oracles below compute the same formulas densely (every
coverer at every slot; the dense rows of ``SafetyFilter.constraints``): elementwise the
same operations, so the results must be equal bit for bit.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from law_support import config_law

from swarm_bridge.config import load_config
from swarm_bridge.flock.geometry import neighbour_geometry
from swarm_bridge.flock.safety import TOLERANCE, finite_rows
from swarm_bridge.flock.spaced import (
    CLOSE_MARGIN,
    COVER_FULL,
    COVER_MARGIN,
    COVER_OUTER,
    COVERERS,
    FAR,
    shell_weight,
    smoothstep,
    spaced_terms,
)


def oracle_approach_weight(law, own, others, valid):
    """(M, Q) approach weights: every one of the K nearest coverers tested at every slot."""
    cfg, d, f = law.spaced, law.d, law.dim
    geo = neighbour_geometry(own, others, f)
    sight = valid & (geo.distance < law.b) & (geo.distance > 0.0)
    close = sight & (geo.distance < (max(cfg.member_radius, cfg.shell) + CLOSE_MARGIN) * d)
    w = np.where(close, shell_weight(geo.distance, d, cfg.shell_full, cfg.shell), 0.0)
    member = np.where(close, shell_weight(geo.distance, d, cfg.member_radius - cfg.member_fade,
                                          cfg.member_radius), 0.0)
    embedded = np.minimum(member.sum(axis=1), 1.0)[:, None]
    reach = 1.0 - embedded + embedded * smoothstep((geo.distance - FAR * law.c)
                                                   / ((1.0 - FAR) * law.c))
    k = min(COVERERS, valid.shape[1])
    near = np.argsort(np.where(sight, geo.distance, np.inf), axis=1, kind="stable")[:, :k]
    agent = np.arange(own.shape[0])[:, None]
    coverage = np.zeros(valid.shape)
    twice = 2.0 * np.maximum(geo.distance, 1e-9)
    for slot in range(k):
        j = near[:, slot, None]
        r = geo.distance[agent, j]
        weight = np.where(sight[agent, j], shell_weight(r, d, COVER_FULL, COVER_OUTER), 0.0)
        cos = geo.unit[agent, j, 0] * geo.unit[..., 0]
        for axis in range(1, f):
            cos = cos + geo.unit[agent, j, axis] * geo.unit[..., axis]
        cone = (smoothstep((cos - r / twice) / COVER_MARGIN)
                * smoothstep((geo.distance - r) / (0.5 * d)) * weight)
        coverage = np.maximum(coverage, cone)
    beyond = sight & (w < 1.0)
    return np.where(beyond, (1.0 - w) * reach * smoothstep(1.0 - 2.0 * coverage), 0.0)


@st.composite
def flocks(draw):
    """own (M, 2f), others (M, Q, 2f), valid (M, Q): jittered lattice-like clouds of a
    few to a hundred slots (both coverage passes), with a coincident slot."""
    dim = draw(st.sampled_from([2, 3]))
    m = draw(st.integers(1, 6))
    q = draw(st.sampled_from([0, 1, 3, 9, 40, 90]))
    spread = draw(st.floats(10.0, 90.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    own = np.concatenate([rng.uniform(-spread, spread, (m, dim)),
                          rng.uniform(-3.0, 3.0, (m, dim))], axis=1)
    others = np.concatenate([rng.uniform(-spread, spread, (m, q, dim)),
                             rng.uniform(-3.0, 3.0, (m, q, dim))], axis=2)
    others[:, :1, :dim] = own[:, None, :dim]
    valid = rng.random((m, q)) < 0.85
    return dim, own, others, valid


@settings(max_examples=80, deadline=None)
@given(flocks())
def test_spaced_approach_weights_are_the_dense_formula(flock) -> None:
    dim, own, others, valid = flock
    # the oracle is the coverage formula alone: link_radius's chains (which only take
    # weights away) are pinned in test_flock_strategies.py
    law = config_law(load_config(None, {"swarm.dim": dim, "flock.strategy": "spaced",
                                        "spaced.link_radius": 0.0}))
    terms = spaced_terms(law, own, others, valid)
    np.testing.assert_array_equal(terms.approach_weight,
                                  oracle_approach_weight(law, own, others, valid))


def oracle_filter(safety, own, others, valid, nominal):
    """The filter on the dense rows of ``constraints``: activity from every row, the QP
    rows of the active agents by ``finite_rows`` (finite inputs)."""
    G, h = safety.constraints(own, others, valid)
    lhs = np.einsum("mcf,mf->mc", G, nominal)
    norm = np.sqrt(np.einsum("mf,mf->m", nominal, nominal))
    active = np.any(lhs > h + TOLERANCE, axis=1) | (norm > safety.max_accel * (1 + 1e-12))
    out = nominal.copy()
    index = np.flatnonzero(active)
    if index.size:
        out[index] = safety._solve(*finite_rows(G[index], h[index]), nominal[index],
                                   own[index])
    return out


@settings(max_examples=60, deadline=None)
@given(flocks(), st.floats(0.5, 8.0), st.booleans())
def test_safety_filter_is_the_dense_form(flock, push: float, fenced: bool) -> None:
    dim, own, others, valid = flock
    overrides = {"swarm.dim": dim, "flock.strategy": "spaced", "safety.enabled": True}
    if fenced:
        overrides["safety.geofence_box"] = [-40.0, 40.0, -40.0, 40.0]
    law = config_law(load_config(None, overrides))
    rng = np.random.default_rng(int(abs(own[0, 0]) * 1e6) % 2**32)
    nominal = rng.uniform(-push, push, (own.shape[0], dim))
    expected = oracle_filter(law.safety, own, others, valid, nominal)
    np.testing.assert_array_equal(law.safety(own, others, valid, nominal), expected)
