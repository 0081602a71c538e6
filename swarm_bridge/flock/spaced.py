"""``spaced``: an LQR tracking a reference that keeps the spacing d (the product default).

Same idea as the paper: the flock is a reference-generation problem, ``u_i = -K (x_i -
r_i)`` with r_i built from the states agent i measured. What changes is r_i, designed so
that its equilibrium is a lattice at spacing d and not a compressed blob:

1. Shell spring. Neighbours in the shell (distance < ``shell`` d = 1.3 d) count with a
   smooth weight w_j (1 below ``shell_full`` d = 1.1 d, a cosine to 0 at the shell's
   edge). The position reference is shifted by the weighted mean of
   ``(x_j - d n_ij) - x_i = (|p_j - p_i| - d) n_ij`` over the shell (the paper's shifted
   states, restricted to the nearest shell and divided by ``max(sum w, 1)`` so that a
   neighbour entering the shell fades in). Every agent whose shell neighbours all sit at
   d has a zero shift: a triangular lattice at spacing d (next shell at sqrt(3) d = 1.73 d,
   outside the shell) is an equilibrium, whatever N.
2. Cohesion that vanishes inside a flock. A neighbour j in sight (distance < b) but not in
   the shell pulls agent i only if no shell neighbour lies in roughly the same direction
   (within ``shadow_angle`` = 40 deg, fading over ``shadow_fade`` = 15 deg): such a j is
   already reached through that neighbour. In a lattice every direction toward the rest
   of the flock is within 30 deg of a shell neighbour, so the pull is zero at the
   equilibrium (no compression), while an agent or sub-flock with open sight toward
   others is pulled at up to ``pull`` d of reference shift (saturated), as fast as the
   command limit allows, and lands on the shell spring.
3. Navigation through the reference. The destination is a virtual agent seen at any
   distance, subject to the same shadowing and silent within ``goal_radius`` d: the front
   of the flock is drawn to the destination, the rest follows through the springs and the
   cohesion, and nothing pulls once the flock has gathered around it. (The plain
   navigation term ``-K_g (x_i - x_g)`` on every agent would pull the whole lattice onto
   one point: the compression this strategy exists to avoid.)
4. Velocity consensus: the velocity reference is the w-weighted mean velocity of the
   shell, blended (by ``1 - min(sum w, 1)``) with the mean velocity of the agents in sight,
   and with the destination velocity where the destination pulls; nothing in sight and
   no destination: zero (the paper's brake).

The LQR gain K is the paper's; the result goes through the command limit and the safety
filter like every strategy. Frame: swarm ENU; shapes as in :mod:`strategies`.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from swarm_bridge.flock.geometry import neighbour_geometry
from swarm_bridge.flock.strategies import lqr_tracking, register

if TYPE_CHECKING:
    from swarm_bridge.flock.law import FlockLaw

SHADOWERS = 10
"""How many nearest neighbours are tested as shadowing shell neighbours."""
DRIFT = 0.1
"""Share of the velocity reference anchored to rest (or to the destination velocity)."""


def smoothstep(x: np.ndarray) -> np.ndarray:
    """``3 x^2 - 2 x^3`` of x clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def shell_weight(distance: np.ndarray, d: float, full: float, outer: float) -> np.ndarray:
    """1 below ``full`` d, a cosine down to 0 at ``outer`` d, 0 beyond (distance in m)."""
    x = (distance / d - full) / (outer - full)
    return np.where(x <= 0.0, 1.0, np.where(x < 1.0, 0.5 * (1.0 + np.cos(np.pi * x)), 0.0))


@lru_cache(maxsize=8)
def _without_goal(law: FlockLaw) -> FlockLaw:
    """The same law without its plain navigation term (spaced navigates through r_i)."""
    import dataclasses

    return dataclasses.replace(law, goal=None, safety=None)


class SpacedTerms(NamedTuple):
    """The parts of the reference, for inspection: (M, f) shifts in m, (M, f) m/s, (M, Q)."""

    spring: np.ndarray
    pull: np.ndarray
    reference: np.ndarray
    pull_weight: np.ndarray


@register("spaced")
def spaced(law: FlockLaw, own: np.ndarray, others: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The spacing-keeping reference of the module doc, tracked by the paper's LQR.

    Shapes: own (M, 2f), others (M, Q, 2f), valid (M, Q); returns (M, f) in m/s^2, ENU.
    """
    reference = spaced_terms(law, own, others, valid).reference
    return lqr_tracking(_without_goal(law) if law.goal is not None else law, own, reference,
                        np.ones(own.shape[0], dtype=bool))


def spaced_terms(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                 valid: np.ndarray) -> SpacedTerms:
    """The spring shift, the pull (cohesion and destination) and the reference (M, 2f)."""
    f = law.dim
    cfg = law.spaced
    d = law.d
    geo = neighbour_geometry(own, others, f)
    sight = valid & (geo.distance < law.b) & (geo.distance > 0.0)
    w = np.where(sight, shell_weight(geo.distance, d, cfg.shell_full, cfg.shell), 0.0)
    total = w.sum(axis=1)
    stretch = np.where(sight, geo.distance - d, 0.0)
    squeeze = np.minimum(stretch, 0.0)
    shift = (np.einsum("mq,mqf->mf", w * (stretch - squeeze), geo.unit)
             / np.maximum(total, 1.0)[:, None]
             + np.einsum("mq,mqf->mf", squeeze, geo.unit))

    # shadowing: the nearest few neighbours, weighted by their shell weight
    q = others.shape[1]
    k = min(SHADOWERS, q)
    if k < q:
        near = np.argpartition(np.where(sight, geo.distance, np.inf), k - 1, axis=1)[:, :k]
    else:
        near = np.broadcast_to(np.arange(q), (own.shape[0], q))
    w_near = np.minimum(3.0 * np.take_along_axis(w, near, axis=1), 1.0)
    n_near = np.take_along_axis(geo.unit, near[..., None], axis=1)
    cos_full = math.cos(math.radians(cfg.shadow_angle))
    cos_none = math.cos(math.radians(cfg.shadow_angle + cfg.shadow_fade))

    def shadow(directions: np.ndarray) -> np.ndarray:
        """(M, P) shadow in [0, 1] of unit directions (M, P, f) by the shell neighbours."""
        cos = np.einsum("mpf,mkf->mpk", directions, n_near)
        cone = smoothstep((cos - cos_none) / (cos_full - cos_none))
        return (cone * w_near[:, None, :]).max(axis=2) if k else np.zeros(cos.shape[:2])

    embedded = np.minimum(total, 1.0)
    far = smoothstep((geo.distance - law.c) / (0.25 * law.c))
    reach = (1.0 - embedded)[:, None] + embedded[:, None] * far
    pull_weight = np.where(sight, (1.0 - w) * (1.0 - shadow(geo.unit)) * reach, 0.0)
    pull_total = pull_weight.sum(axis=1)
    limit = cfg.pull * d
    pull = np.einsum("mq,mqf->mf", pull_weight * np.minimum(stretch, limit), geo.unit) / (
        np.maximum(pull_total, 1.0)[:, None])

    in_sight = sight.sum(axis=1)
    v_sight = np.einsum("mq,mqf->mf", sight.astype(float), others[..., f:]) / np.maximum(
        in_sight, 1)[:, None]
    v_shell = np.einsum("mq,mqf->mf", w, others[..., f:]) / np.maximum(total, 1e-12)[:, None]
    blend = np.minimum(total, 1.0)[:, None]
    v_ref = (1.0 - DRIFT) * (0.5 * blend * v_shell + (1.0 - 0.5 * blend) * v_sight)

    if law.goal is not None:
        to_goal = law.goal[None, :f] - own[:, :f]
        dist_goal = np.sqrt(np.einsum("mf,mf->m", to_goal, to_goal))
        unit_goal = to_goal / np.maximum(dist_goal, 1e-12)[:, None]
        radius = cfg.goal_radius * d
        reach = smoothstep((dist_goal - radius) / (0.5 * d))
        goal_weight = reach * (1.0 - shadow(unit_goal[:, None, :])[:, 0])
        pull = pull + goal_weight[:, None] * _saturate(to_goal, limit)
        v_ref = v_ref + goal_weight[:, None] * (law.goal[None, f:] - v_ref) + DRIFT * law.goal[
            None, f:]
    pull = _saturate(pull, limit)
    reference = np.concatenate([own[:, :f] + shift + pull, v_ref], axis=1)
    return SpacedTerms(shift, pull, reference, pull_weight)


def _saturate(vectors: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of (M, f) down to norm ``limit`` (m) where longer."""
    norm = np.sqrt(np.einsum("mf,mf->m", vectors, vectors))
    return vectors * np.minimum(1.0, limit / np.maximum(norm, 1e-12))[:, None]
