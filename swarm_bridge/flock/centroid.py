"""An agreed estimate of the flock's centroid: average consensus over the agents in sight.

``spaced`` navigates by the centroid of its flock (the anchor velocity points from the
centroid to the destination). The estimate one agent can make alone, the mean position
of the agents in its sight (< b), differs from agent to agent once the lattice is wider
than the sight (N >= 100 at d = 12 m, b = 80 m), and the differing anchors press the
lattice together at the destination (docs/flock-benchmark.md, mechanism 3). Here every
agent carries an estimate x_i of the centroid instead, stored as the offset
``z_i = x_i - p_i`` from its own position so that the estimate moves with the agent
(the feed-forward of dynamic average consensus: a flock that translates rigidly moves
every estimate with it), and mixes it at each tick with its neighbours' (DeGroot's
averaging, the discrete form of Olfati-Saber and Murray's consensus; "dynamic average
consensus": Freeman, Yang and Lynch 2006; Zhu and Martinez 2010)::

    x_i = p_i + z_i
    a_ij = s_ij / (1 + max(D_i, D_j)),  D_i = sum_j s_ij   (j in sight, s_ij the weight
                                                           of spaced's own estimate)
    z_i <- z_i + kappa sum_j a_ij (x_j - x_i),   kappa = min(consensus_rate * dt, 1)

with Metropolis weights a_ij (Xiao, Boyd and Lall 2005): symmetric, so that the sum of
the offsets stays 0 and the mean of the estimates is the true centroid at every tick,
and sum_j a_ij < 1, so that each step is a convex combination, stable for any N. The
estimates of a connected flock agree (the spread shrinks by the second eigenvalue of the
averaging: a few ticks over a sight of 6.7 d), so they agree on the centroid itself,
and an agreed estimate gives every agent the same anchor velocity, which moves the
lattice without pressing it. Started at z = 0 (each agent's own position); a lone agent
keeps z = 0 and navigates by its own position.

The live agent (:mod:`swarm_bridge.agent.tick`) gets each neighbour's z_j and D_j with
its state, as an optional record attached to it
(:func:`swarm_bridge.share.codec.decode_centroid`). The sum stays 0 only while each
pair's exchange is symmetric, as in the synchronous simulator; with asynchronous agents,
missed ticks and degrees that change it drifts, which moves the agreed point (not the
agreement): measured in docs/flock-benchmark.md, "The live agent".
Shapes as in :mod:`swarm_bridge.flock.strategies`; frame swarm ENU.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarm_bridge.flock.geometry import cosine_fade, neighbour_geometry
from swarm_bridge.flock.spaced import SIGHT_FULL

if TYPE_CHECKING:
    from swarm_bridge.flock.law import FlockLaw


def consensus_enabled(law: FlockLaw) -> bool:
    """Whether the law navigates by agreed centroids: ``spaced`` with a destination and
    ``spaced.consensus_rate`` > 0."""
    return law.strategy == "spaced" and law.goal is not None and law.spaced.consensus_rate > 0.0


def sight_weights(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                  valid: np.ndarray) -> np.ndarray:
    """(M, Q) weights s_ij of the agents in sight: 1 below 0.75 b, a cosine to 0 at b
    (those of ``spaced``'s own centroid estimate; symmetric in i and j)."""
    distance = neighbour_geometry(own, others, law.dim).distance
    sight = valid & (distance < law.b) & (distance > 0.0)
    return np.where(sight, cosine_fade((distance / law.b - SIGHT_FULL) / (1.0 - SIGHT_FULL)),
                    0.0)


def consensus_step(law: FlockLaw, own: np.ndarray, others: np.ndarray, seen: np.ndarray,
                   offset: np.ndarray, others_offset: np.ndarray,
                   others_degree: np.ndarray, dt: float,
                   degree: np.ndarray | None = None, leak: float = 0.0) -> np.ndarray:
    """The new offsets z_i (M, f), m, after one tick of length ``dt`` (s).

    own (M, 2f) and others (M, Q, 2f) states, ``seen`` (M, Q) their
    :func:`sight_weights`; ``offset`` (M, f) the agents' offsets z_i, ``others_offset``
    (M, Q, f) their neighbours' z_j and ``others_degree`` (M, Q) the neighbours' degrees
    D_j (the sums of their own sight weights; 0 in empty slots). ``degree`` (M,): the
    agents' own D_i in the Metropolis weights, default this tick's ``seen.sum(axis=1)``;
    the live agent passes the one its neighbours hold (its last published), so that both
    sides of a pair weigh it alike. ``leak`` (1/s, the live agent's
    ``agent.consensus_leak``): after mixing, each estimate moves ``min(leak dt, 1)`` of
    the way to the agent's own estimate, the sight-weighted mean position of itself and
    the agents in ``seen``; that forgets what asymmetric mixing moved the mean of the
    estimates by (the sum is no longer kept: the mean tends to the mean of the own
    estimates, the centroid itself where the flock is within 0.75 b of every agent).
    """
    f = law.dim
    sight = seen.sum(axis=1)
    if degree is None:
        degree = sight
    metropolis = seen / (1.0 + np.maximum(degree[:, None], others_degree))
    estimate = own[:, :f] + offset
    theirs = others[..., :f] + others_offset
    pull = (np.matmul(metropolis[:, None, :], theirs)[:, 0]
            - metropolis.sum(axis=1)[:, None] * estimate)
    kappa = min(law.spaced.consensus_rate * dt, 1.0)
    mixed = offset + kappa * pull
    if leak <= 0.0:
        return mixed
    own_estimate = (own[:, :f] + np.matmul(seen[:, None, :], others[..., :f])[:, 0]) / (
        1.0 + sight)[:, None]
    return mixed + min(leak * dt, 1.0) * (own_estimate - own[:, :f] - mixed)


def agent_consensus_step(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                         valid: np.ndarray, offset: np.ndarray, others_offset: np.ndarray,
                         others_degree: np.ndarray, dt: float, published: float,
                         leak: float = 0.0) -> tuple[np.ndarray, float]:
    """One agent's :func:`consensus_step` and :func:`sight_weights` in one (the live
    agent's tick, M = 1, in fewer array operations): the new offset z_i (f,) m and this
    tick's degree D_i.

    own (2f,) and others (q, 2f) states, ``valid`` (q,) the neighbours that sent a record,
    ``offset`` (f,) z_i, ``others_offset`` (q, f) and ``others_degree`` (q,) their records;
    the Metropolis weights use ``max(published, D_i)`` as the own degree. The same numbers
    as ``consensus_step(..., degree=[max(published, D_i)], leak=leak)`` (tested).
    """
    f = law.dim
    delta = others[:, :f] - own[:f]
    distance = np.sqrt(np.einsum("qf,qf->q", delta, delta))
    # cosine_fade's numbers in four ufuncs: cos(0) = 1 and cos(pi) = -1 exactly
    ramp = np.minimum(np.maximum((distance / law.b - SIGHT_FULL) / (1.0 - SIGHT_FULL), 0.0),
                      1.0)
    seen = 0.5 * (1.0 + np.cos(np.pi * ramp))
    seen[~(valid & (distance < law.b) & (distance > 0.0))] = 0.0
    degree = float(seen.sum())
    if degree == 0.0:
        return offset, degree
    metropolis = seen / (1.0 + np.maximum(max(published, degree), others_degree))
    estimate = own[:f] + offset
    pull = metropolis @ (others[:, :f] + others_offset) - metropolis.sum() * estimate
    mixed = offset + min(law.spaced.consensus_rate * dt, 1.0) * pull
    if leak <= 0.0:
        return mixed, degree
    own_estimate = (own[:f] + seen @ others[:, :f]) / (1.0 + degree)
    return mixed + min(leak * dt, 1.0) * (own_estimate - own[:f] - mixed), degree


def swarm_consensus_step(law: FlockLaw, states: np.ndarray, offsets: np.ndarray,
                         dt: float) -> np.ndarray:
    """:func:`consensus_step` of a whole swarm (N, 2f) whose agents all see each other's
    states, offsets (N, f) and degrees."""
    n = states.shape[0]
    others = np.broadcast_to(states[None, :, :], (n, n, states.shape[1]))
    others_offset = np.broadcast_to(offsets[None, :, :], (n, n, offsets.shape[1]))
    seen = sight_weights(law, states, others, ~np.eye(n, dtype=bool))
    others_degree = np.broadcast_to(seen.sum(axis=1)[None, :], (n, n))
    return consensus_step(law, states, others, seen, offsets, others_offset, others_degree, dt)


def agents_consensus_step(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                          valid: np.ndarray, offset: np.ndarray, others_offset: np.ndarray,
                          others_degree: np.ndarray, dt: np.ndarray, published: np.ndarray,
                          leak: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`agent_consensus_step` of M agents in one call (a host's batch of live
    agents): the new offsets z_i (M, f) m and this tick's degrees D_i (M,).

    own (M, 2f) and others (M, Q, 2f) states, ``valid`` (M, Q) the slots of neighbours
    that sent a record (False in empty slots), ``offset`` (M, f), ``others_offset``
    (M, Q, f) and ``others_degree`` (M, Q) their records, ``dt`` (M,) s each agent's step
    and ``published`` (M,) the degrees its neighbours hold. Row k is agent k's own step
    (the same operations, summed in another order: equal to rounding, tested); an agent
    with nobody in sight keeps its offset.
    """
    f = law.dim
    delta = others[..., :f] - own[:, None, :f]
    distance = np.sqrt(np.einsum("mqf,mqf->mq", delta, delta))
    ramp = np.minimum(np.maximum((distance / law.b - SIGHT_FULL) / (1.0 - SIGHT_FULL), 0.0),
                      1.0)
    seen = 0.5 * (1.0 + np.cos(np.pi * ramp))
    seen[~(valid & (distance < law.b) & (distance > 0.0))] = 0.0
    degree = seen.sum(axis=1)
    metropolis = seen / (1.0 + np.maximum(np.maximum(published, degree)[:, None],
                                          others_degree))
    estimate = own[:, :f] + offset
    pull = (np.einsum("mq,mqf->mf", metropolis, others[..., :f] + others_offset)
            - metropolis.sum(axis=1)[:, None] * estimate)
    mixed = offset + np.minimum(law.spaced.consensus_rate * dt, 1.0)[:, None] * pull
    if leak > 0.0:
        own_estimate = (own[:, :f] + np.einsum("mq,mqf->mf", seen, others[..., :f])) / (
            1.0 + degree)[:, None]
        mixed = mixed + np.minimum(leak * dt, 1.0)[:, None] * (own_estimate - own[:, :f]
                                                                - mixed)
    return np.where((degree == 0.0)[:, None], offset, mixed), degree
