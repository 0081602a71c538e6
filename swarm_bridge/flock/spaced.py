"""``spaced``: an LQR tracking a reference that keeps the spacing d (the product default).

Same idea as the paper: flocking is a reference-generation problem, ``u_i = -K (x_i -
r_i)`` with r_i built from the states agent i measured, tracked by the paper's LQR gain
K. What changes is r_i = [p_i + s_i; w_i], designed so that its equilibria are lattices
at spacing d moving together, not a compressed blob:

1. Shell spring (position shift s_i). Neighbours in the shell (distance < ``shell`` d =
   1.3 d) count with a smooth weight w_j: 1 below ``shell_full`` d = 1.1 d, a cosine to 0
   at the shell's edge. s_i is the w-weighted sum of the paper's shifted positions
   relative to p_i, ``(p_j - d n_ij) - p_i = (|p_j - p_i| - d) n_ij``, divided by the
   constant ``coordination`` (3), with a compressed neighbour (closer than d) counted
   in full, and limited to ``shift_limit`` d. The pull toward stretched neighbours is
   shortened by ``pull_tolerance`` d (a dead zone; the push of compressed ones is not)
   for an agent with a neighbour within ``shell_full`` d; one with only faded springs
   (a loose flock at 1.1 to 1.3 d, where the dead zone would swallow them all) pulls in
   full and still contracts:
   a lattice defect whose springs nearly balance stops instead of creeping at 0.05 to
   0.3 m/s for tens of seconds (what kept large flocks above the 0.1 m/s mismatch; a
   measured diagnosis in docs/flock-benchmark.md). Each pair's pull is the same function of
   its distance seen from either side, so the springs derive from one pair potential
   (minimum at d, zero beyond the shell): a triangular lattice at spacing d (next shell
   at sqrt(3) d, outside the shell) has s_i = 0 everywhere, whatever N; so has a 3-D
   flock's close-packed lattice (f = 3: 12 neighbours at d, the next shell at sqrt(2) d
   = 1.41 d, also outside it). A 3-D flock's altitude bounds are the safety filter's.
2. Velocity consensus: ``w_i = v_i + (sum_j w_j (v_j - v_i) + anchor (v_a - v_i)) /
   coordination``, the shell neighbours' velocities (the paper's r_v restricted to the
   shell, with the same symmetric weights, so it only dissipates) and an anchor velocity
   v_a: the destination velocity plus the navigation velocity (item 4) when a
   destination is set, else rest, so that an aggregated flock comes to rest (an agent
   with nothing in sight brakes, as in the paper). ``local_anchor`` (default 0) adds
   ``local_anchor (v_a - vbar_i) / coordination`` with vbar_i the w-weighted mean
   velocity of i and its shell neighbours: a damping of the local common motion (a
   coasting pair, the lattice breathing out of a dense start: a velocity field linear in
   the position, which the consensus does not see) that barely brakes an agent moving
   against its neighbours (0 for a pair moving apart symmetrically). ``strain_brake``
   (default 0, off) is for an aggregation from a start denser than the lattice: such a
   lattice expands, every agent carried outward with its neighbours (a velocity field
   linear in the position) and driven only where its springs push. With the key, an
   agent that two or more neighbours push (nearer than 0.97 d) moves without the
   anchor's damping toward rest, and an agent none of whose neighbours is that near gets
   ``strain_brake (0 - vbar_n) / coordination``, vbar_n the shell-weighted mean velocity
   of its neighbours, in the share by which their strain rate (the mean of (v_j - v_i)
   . n_ij / |p_j - p_i|) exceeds the braking curve ``STRAIN_RATE`` x their strain (the
   mean of (|p_j - p_i| - d) / d) in the direction it moves: the lattice that coasts on
   past its spacing is braked, the expansion its compression calls for is not, and an
   agent moving among still neighbours gets nothing (their mean velocity and, by
   symmetry, their strain rate are 0). With a destination the key does nothing (the
   anchor is the destination's drive there; measured slower).
3. Approach only where the flock does not already reach (cohesion that vanishes in a
   connected flock). An agent j in sight (< b) but outside the shell draws agent i at
   up to ``approach_speed`` unless j is *covered* (below). The approach can be a
   velocity reference relative to j: j's velocity plus ``min(approach speed, arrival_gain x
   (|p_j - p_i| - d))`` toward j, a braking curve that lands on the spacing in
   exponential time (Vasarhelyi et al. 2018 brake onto a distance the same way), and it
   replaces the consensus in proportion to the drawing weights' sum (up to 1), so pulls
   that nearly cancel hold an agent with the agents round it instead of letting it
   coast. That is with ``arrival_gain`` > 0 (the default, 0.7 1/s); with 0 the reference is
   absolute, toward j at a speed ramped from 0 at the shell's edge to full speed
   ``approach_ramp`` d beyond it, in charge in proportion to the net pull: agents at the
   flock's edge creep in quadratically, and in navigation an agent drawn to the moving
   flock lags it (measured in docs/flock-benchmark.md). Covered: one of i's
   nearest neighbours k (within 1.5 d, fading out at 2 d), at least d/2 nearer to i than
   j, is also nearer to j than i is (``cos angle(n_ik, n_ij) > |p_k - p_i| / (2 |p_j -
   p_i|)``, with a smooth margin), so that j is reached through k. Coverage above one
   half silences j completely, and an agent that is part of the flock (a neighbour
   within ``member_radius`` d, fully within ``member_fade`` d less) is drawn only toward agents
   beyond 0.7 c, and only at ``embedded_approach_speed`` (1.5 m/s: merging sub-flocks,
   not rushing). The member
   radius (1.4 d, fading over 0.3 d) reaches past the shell so that an agent sitting in
   a hole of the lattice (its neighbours just past 1.3 d) is not chased round it at the
   full approach speed by pulls that cancel, and keeps full membership within 1.1 d so
   that a stretched lattice's agents are not drawn against its springs. With
   ``link_radius`` > 0 (default 0, off) no agent is drawn toward an agent farther than
   that radius which a chain of agents in its sight, every link shorter than it, already
   joins it to: that gap is a bay or a hole of its own flock, not another flock, and
   drawing across it only kicked single agents late (the agent's own first link fades
   over ``LINK_FADE`` below the radius, so its own motion changes this smoothly). In a
   connected flock every other agent is covered, so the approach term is exactly zero
   at the equilibrium and nothing compresses the flock; an isolated agent, or the front
   of a sub-flock facing another, is drawn in at a bounded speed and lands on the
   springs.
4. Navigation through the velocity reference. Every agent estimates the flock's
   centroid as the mean position of the agents in its sight, itself included (weight 1
   below 0.75 b, fading to 0 at b so that the estimate does not jump as agents cross
   the edge of sight), and its
   anchor velocity is the destination velocity plus ``approach_speed`` toward the
   destination from that centroid, ramped down within ``goal_ramp`` d and zero within
   ``goal_tolerance`` d (the estimates of a lattice wider than the sight disagree by
   metres; without the tolerance they press it together for good). The tolerance
   scales with the weight of the neighbours in the estimate, up to one neighbour in
   full sight: an agent alone (holding, climbing) goes to its destination itself.
   Where the agents carry and exchange estimates (``consensus_rate`` > 0: the
   simulator), they agree on the centroid instead (:mod:`swarm_bridge.flock.centroid`),
   every agent gets the same anchor velocity, and no tolerance is needed. The
   flock moves as one lattice and stops with its centroid on the destination. (The plain navigation
   term ``-K_g (x_i - x_g)`` on every agent would pull the whole lattice onto one point:
   the compression this strategy exists to avoid.)

5. Obstacles (vertical cylinders, :mod:`swarm_bridge.flock.obstacles`): a surface
   nearer than d adds to the shift like a compressed neighbour (Olfati-Saber's beta
   agent), and within 2 d the part of the velocity reference heading into an obstacle is
   turned along its surface, so the flock flows round it instead of stopping in front
   of it; the safety filter keeps the hard distance.

The result goes through the command limit and the safety filter like every strategy.
Frame: swarm ENU; shapes as in :mod:`swarm_bridge.flock.strategies`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, NamedTuple

import numpy as np
from scipy.spatial.distance import cdist

from swarm_bridge.flock.geometry import (
    Geometry,
    cosine_fade,
    dead_zone,
    neighbour_geometry,
    saturate,
)
from swarm_bridge.flock.obstacles import steer
from swarm_bridge.flock.strategies import register
from swarm_bridge.section import Finite, Section, non_negative, positive

if TYPE_CHECKING:
    from swarm_bridge.flock.law import FlockLaw

Positive = Annotated[float, positive()]
Tolerance = Annotated[float, non_negative("a finite tolerance >= 0 (x d)")]


class SpacedConfig(Section):
    """The ``[spaced]`` section: parameters of this strategy.

    Distances are multiples of ``flock.d``; the rule 1 <= shell_full < shell <= 1.7 is
    checked by the loader.
    """

    shell_full: Finite = 1.1  # d: shell neighbours count fully below this distance
    shell: Finite = 1.3  # d: outer radius of the shell (weight fades to 0)
    approach_speed: Positive = 6.0  # m/s: toward uncovered agents and the destination
    embedded_approach_speed: Positive = 1.5  # m/s: the same with shell neighbours
    approach_ramp: Positive = 1.0  # d: beyond the shell, over which the approach ramps up
    # weight of the anchor velocity (rest, or navigation) against the shell's weights
    anchor: Annotated[float, positive("a finite weight > 0")] = 0.5
    goal_ramp: Positive = 2.0  # d: the navigation speed ramps down within this distance
    coordination: Positive = 3.0  # the spring and consensus sums are divided by this
    shift_limit: Positive = 0.25  # d: largest norm of the spring's position shift
    # d: the springs' pull toward stretched neighbours is shortened by this (a lattice
    # stops rearranging for less); the push of compressed neighbours is kept in full
    pull_tolerance: Tolerance = 0.05
    # d: an agent with a neighbour nearer than this (fully below it minus member_fade) is
    # part of the flock and approaches only distant gaps, at embedded_approach_speed
    member_radius: Positive = 1.4
    # d: the membership weight fades from 1 to 0 over this width below member_radius
    member_fade: Positive = 0.3
    # d: navigation stops pulling once an agent's own centroid estimate is this near the
    # destination (not with agreed estimates: consensus_rate)
    goal_tolerance: Tolerance = 1.0
    # 1/s: how fast the agents' centroid estimates mix with their neighbours' (average
    # consensus, :mod:`swarm_bridge.flock.centroid`, where the simulator carries them);
    # 0 = each agent's own estimate from its sight
    consensus_rate: Tolerance = 10.0
    # 1/s: > 0, the approach toward an agent j is relative to j's velocity, at
    # min(approach speed, arrival_gain x (|p_j - p_i| - d)), a braking curve that lands on
    # the spacing in exponential time (0.7 with the 1.1-1.4 d membership meets the
    # convergence goal in 5 of 8 cells against 3 for the absolute approach:
    # docs/flock-benchmark.md); 0 = the absolute approach, ramped from the shell's edge
    # over approach_ramp
    arrival_gain: Tolerance = 0.7
    # weight of the anchor velocity (rest, or navigation) against the mean velocity of the
    # agent and its shell neighbours (shell weights), beside ``anchor`` on its own velocity:
    # damps a coasting pair and the lattice's breathing, which the consensus cannot, and
    # hardly an agent moving against its neighbours (0 = off, the default: measured in
    # docs/flock-benchmark.md, not adopted)
    local_anchor: Tolerance = 0.0
    # d: > 0, no agent is drawn toward an agent farther than this that a chain of agents in
    # its sight, each link shorter than this, already joins it to (across a bay or a hole
    # of its own flock, not toward another flock); 0 = off (adopted at 1.5: measured in
    # docs/flock-benchmark.md)
    link_radius: Tolerance = 1.5
    # > 0, aggregation only: the expansion of a start denser than the lattice, at this
    # weight: an agent that two or more neighbours push (nearer than 0.97 d) moves without
    # the anchor's damping toward rest, and the mean velocity of an agent's shell
    # neighbours, none of them that near, is damped toward rest at this weight (like
    # ``anchor``) in the share by which their strain rate exceeds a braking curve of their
    # strain (the lattice coasting on past its spacing); 0 = off (measured in
    # docs/flock-benchmark.md; adopted at 2.0 for planar flocks, configs/spaced-3d.toml
    # keeps 0)
    strain_brake: Tolerance = 2.0

COVERERS = 8
"""How many nearest neighbours are tested as covering a farther agent (a lattice has 6)."""
DENSE_COVERERS = 2
"""The first two coverers are tested at every point (slot in sight beyond the full shell
weight), the others only where an agent is not yet covered to one half (nine in ten of a
lattice's points are by then): a speed-up, the same approach weights."""
ONE_PASS = 2048
"""The coverers are all tested at every slot at once where M Q K is at most this (the
same maximum as the two passes of :func:`_coverage`)."""
FAR = 0.7
"""An agent with shell neighbours approaches only agents farther than this share of c."""
COVER_FULL, COVER_OUTER = 1.5, 2.0
"""A neighbour covers fully below 1.5 d, not at all beyond 2 d (a stretched lattice still
covers: only a real gap in the flock should draw agents across it)."""
SIGHT_FULL = 0.75
"""Agents in sight count fully in the centroid estimate below this share of b, fading to
nothing at b (a hard edge makes the estimate jump as agents cross it)."""
OBSTACLE_REACH, OBSTACLE_LOOK = 1.0, 2.0
"""d: an obstacle surface nearer than 1 d pushes like a compressed neighbour; one nearer
than 2 d turns the velocity reference along it (:func:`obstacles.steer`)."""
COVER_MARGIN = 0.15
"""Width of the smooth edge of the coverage test, in cosine units."""


LINK_FADE = 0.2
"""d: an agent's own first link of a chain (``link_radius``) weighs 1 up to this much
below the radius, fading to 0 at it."""


STRAIN_RATE = 8.0
"""1/s: the strain brake's braking curve, the strain rate allowed per unit of strain (a
compressed neighbourhood expands freely, one at its spacing or stretched is braked)."""
RATE_FLOOR = 0.002
"""1/s: the strain brake's share is the excess strain rate over the larger of the rate
and this (continuous where the rate changes sign)."""
PUSH_BAND = 0.01
"""d: a neighbour nearer than (1 - 2 x this) d pushes an agent, one farther than (1 - this)
d does not; a smoothstep between. An agent with no pushing neighbour can be strain-braked;
one pushed by ``CROWD`` or more moves without the damping toward rest."""
CROWD = 2.0
"""Pushing neighbours (the smooth count) from which an aggregating agent is relieved of
the anchor's damping toward rest in full (none at CROWD - 1): the dense start, where most
agents have several, and not a single close pair of a small flock."""


CLOSE_MARGIN = 0.1
"""d: the springs' and the membership's weights are computed only at slots nearer than
the member radius plus this (they are exactly 0 beyond the radius; the margin keeps the
rounding of the boundary on the computed side)."""


def _scattered(values: np.ndarray, flat: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """An array of ``shape``, ``values`` at the flat indices ``flat``, 0 elsewhere."""
    out = np.zeros(shape)
    out.reshape(-1)[flat] = values
    return out


def smoothstep(x: np.ndarray) -> np.ndarray:
    """``3 x^2 - 2 x^3`` of x clipped to [0, 1] (a new array)."""
    return smoothstep_inplace(np.array(x, dtype=float))


def smoothstep_inplace(x: np.ndarray) -> np.ndarray:
    """:func:`smoothstep` of a float array, written over ``x`` (one temporary; the clip
    as a maximum and a minimum, which cost less than ``np.clip`` on small arrays)."""
    np.maximum(x, 0.0, out=x)
    np.minimum(x, 1.0, out=x)
    ramp = 2.0 * x
    np.subtract(3.0, ramp, out=ramp)
    x *= x
    x *= ramp
    return x


def shell_weight(distance: np.ndarray, d: float, full: float, outer: float) -> np.ndarray:
    """1 below ``full`` d, a cosine down to 0 at ``outer`` d, 0 beyond (distance in m)."""
    return cosine_fade((distance / d - full) / (outer - full))


class SpacedTerms(NamedTuple):
    """The parts of the reference, for inspection: shift s_i (M, f) m, approach velocity
    (M, f) m/s, reference (M, 2f), and each slot's approach weight (M, Q) in [0, 1]."""

    shift: np.ndarray
    approach: np.ndarray
    reference: np.ndarray
    approach_weight: np.ndarray


@register("spaced")
def spaced(law: FlockLaw, own: np.ndarray, others: np.ndarray, valid: np.ndarray,
           centroid: np.ndarray | None = None) -> np.ndarray:
    """``-K (x_i - r_i)`` with the spacing-keeping reference of the module doc.

    Shapes: own (M, 2f), others (M, Q, 2f), valid (M, Q); returns (M, f) in m/s^2, ENU.
    ``centroid`` (M, f), m: agreed centroid estimates (:mod:`swarm_bridge.flock.centroid`)
    that replace each agent's own estimate from its sight.
    """
    reference = spaced_terms(law, own, others, valid, centroid).reference
    return -(own - reference) @ law.K.T


def _cone(normal: np.ndarray, direction: np.ndarray,
          r: np.ndarray, twice: np.ndarray, distance: np.ndarray, weight: np.ndarray,
          d: float) -> np.ndarray:
    """How fully a coverer (unit vector ``normal``, (f, ...), at ``r`` m, shell weight
    ``weight``) covers the points at unit ``direction`` (f, ...) and ``distance`` m
    (``twice`` = 2 distance): the cone test times the "at least d/2 nearer" test, both
    smoothed; any shapes that broadcast (after the leading component axis)."""
    cos = normal[0] * direction[0]
    for axis in range(1, len(normal)):
        cos += normal[axis] * direction[axis]
    cos -= r / twice
    cos /= COVER_MARGIN
    cone = smoothstep_inplace(cos)
    nearer = distance - r
    nearer /= 0.5 * d
    cone *= smoothstep_inplace(nearer)
    cone *= weight
    return cone


def _coverage(geo: Geometry, sight: np.ndarray, points: np.ndarray, rows: np.ndarray,
              open_: np.ndarray, d: float) -> np.ndarray:
    """(P,) in [0, 1]: how far the slots at the flat indices ``points`` into (M, Q), of
    agents ``rows`` (P,), are reached through one of the agent's nearest neighbours at
    least d / 2 nearer (the cone test, :func:`_cone`), where ``open_`` (P,); meaningless
    elsewhere, and only exact below one half (a slot covered to one half is silenced:
    ``smoothstep(1 - 2 covered)`` is 0 from there on).

    The maximum over the candidate coverers (the K nearest slots in ``sight`` (M, Q)) in
    two passes: the first ``DENSE_COVERERS`` together at every point, (2, P), then the
    other K - 2 at once, (K - 2, F), at the F open points still below one half (one in
    ten of a lattice's), so that every temporary stays small and the numpy calls few; a
    small batch (M Q K <= ``ONE_PASS``) tests all K at every slot in one pass. The
    coverers' unit vectors, distances and weights are held in one (f + 2, K, M) table,
    taken by agent for each point.
    """
    m_count, q_count = sight.shape
    f = geo.unit.shape[2]
    k = min(COVERERS, q_count)
    if k == 0:  # no neighbour slots: nothing to cover
        return np.zeros(points.size)
    if k < q_count:
        near = np.argpartition(np.where(sight, geo.distance, np.inf), k - 1, axis=1)[:, :k]
    else:
        near = np.broadcast_to(np.arange(q_count), (m_count, q_count))
    flat = near + q_count * np.arange(m_count)[:, None]  # (M, K) flat indices into (M, Q)
    units = geo.unit.transpose(2, 0, 1)  # the (f, M, Q) storage
    coverers = np.empty((f + 2, k, m_count))
    coverers[:f] = np.take(units.reshape(f, -1), flat.T, axis=1)  # (f, K, M)
    r_near = geo.distance.reshape(-1)[flat]
    coverers[f] = r_near.T
    coverers[f + 1] = np.where(sight.reshape(-1)[flat], shell_weight(r_near, d, COVER_FULL,
                                                                     COVER_OUTER), 0.0).T
    # a small batch (the live agent's) tests every coverer at every slot in one pass:
    # fewer numpy calls where their cost per call outweighs the arithmetic
    if m_count * q_count * k <= ONE_PASS:
        dense = coverers[:, :, :, None]  # (f + 2, K, M, 1)
        twice = 2.0 * np.maximum(geo.distance, 1e-9)
        return _cone(dense[:f], units[:, None], dense[f], twice, geo.distance, dense[f + 1],
                     d).max(axis=0).reshape(-1)[points]
    # the first pass at the points alone (each with its agent's first coverers), not at
    # every slot: a swarm's slots out of sight are a third of them
    at_units = np.take(units.reshape(f, -1), points, axis=1)  # (f, P)
    at_distance = geo.distance.reshape(-1)[points]
    at_twice = 2.0 * np.maximum(at_distance, 1e-9)
    first = min(DENSE_COVERERS, k)
    dense = np.take(coverers[:, :first], rows, axis=2)  # (f + 2, first, P)
    best = _cone(dense[:f], at_units[:, None], dense[f], at_twice, at_distance, dense[f + 1],
                 d).max(axis=0)
    if first == k:
        return best
    # the open points still below one half, as indices into the points
    still = np.flatnonzero(open_ & (best < 0.5))
    rest = np.take(coverers[:, first:], rows[still], axis=2)  # (f + 2, K - first, F)
    cone = _cone(rest[:f], np.take(at_units, still, axis=1)[:, None], rest[f],
                 at_twice[still], at_distance[still], rest[f + 1], d)
    best[still] = np.maximum(best[still], cone.max(axis=0))
    return best


def _joined(own: np.ndarray, others: np.ndarray, sight: np.ndarray, distance: np.ndarray,
            rows: np.ndarray, targets: np.ndarray, radius: float, fade: float) -> np.ndarray:
    """(R, Q) in [0, 1]: how firmly the slots ``targets`` (R, Q) of the agents ``rows``
    (R,) are joined to the agent by a chain of agents in its ``sight`` (M, Q): every link
    shorter than ``radius`` m, and the agent's own first link weighing 1 below ``radius -
    fade`` m, a cosine to 0 at ``radius`` (the largest such weight over the chains), so
    that the agent's own motion across the radius changes it continuously. Exact at the
    targets only.

    ``own`` (M, 2f) and ``others`` (M, Q, 2f) are the states, ``distance`` (M, Q) m from
    each agent to its slots. Reachability one hop at a time (a product with the links
    among the slots), from the full first links together and from each faded one alone,
    for as long as an agent's reach grows and a target is not yet reached in full; a
    broadcast swarm's slots (stride 0 on M) are the same for every agent and have one
    link matrix.
    """
    f = own.shape[1] // 2
    seen = sight[rows]
    first = np.where(seen, cosine_fade((distance[rows] - (radius - fade)) / fade), 0.0)
    faded = (first > 0.0) & (first < 1.0)
    groups = 1 + int(faded.sum(axis=1).max(initial=0))
    # group 0: the full first links, together; group g: the g-th faded one of each row
    strength = np.zeros((rows.size, groups))
    reached = np.zeros((rows.size, groups, seen.shape[1]), dtype=bool)
    reached[:, 0] = first >= 1.0
    strength[:, 0] = 1.0
    row_f, slot_f = np.nonzero(faded)
    rank = np.cumsum(faded, axis=1)[row_f, slot_f]
    reached[row_f, rank, slot_f] = True
    strength[row_f, rank] = first[row_f, slot_f]
    shared = others.strides[0] == 0
    if shared:  # one (Q, Q) matrix: scipy's pairwise squares, the same sums as below
        positions = others[0, :, :f]
        squares = cdist(positions, positions, "sqeuclidean")
    else:
        positions = others[rows, :, :f]
        gaps = positions[..., :, None, :] - positions[..., None, :, :]
        squares = np.einsum("...pqf,...pqf->...pq", gaps, gaps)
    # float32 counts are exact here (at most Q per entry); only their sign is read
    links = (squares < radius * radius).astype(np.float32)
    count = reached.sum(axis=(1, 2))
    active = np.flatnonzero((targets & ~reached[:, 0]).any(axis=1))
    while active.size:
        now = reached[active]
        if shared:  # one product for every row and group
            hop = (now.reshape(-1, links.shape[0]).astype(np.float32) @ links
                   ).reshape(now.shape)
        else:
            hop = now.astype(np.float32) @ links[active]
        grown = now | (seen[active, None] & (hop > 0.0))
        reached[active] = grown
        total = grown.sum(axis=(1, 2))
        keep = (total > count[active]) & (targets[active] & ~grown[:, 0]).any(axis=1)
        count[active] = total
        active = active[keep]
    return (strength[:, :, None] * reached).max(axis=1)


def _strain_share(rows: np.ndarray, w_c: np.ndarray, strain_c: np.ndarray,
                  radial_c: np.ndarray, m_count: int) -> np.ndarray:
    """(M,) in [0, 1]: how far each agent's neighbourhood expands (or contracts) beyond the
    braking curve ``STRAIN_RATE`` x its strain, in the direction it moves, times the shell
    weights' sum up to 1 (a neighbour entering the shell changes it continuously).

    At the close slots of agents ``rows`` (C,): shell weights ``w_c``, strains ``strain_c``
    = (|p_j - p_i| - d) / d and strain rates ``radial_c`` = (v_j - v_i) . n_ij / |p_j -
    p_i|, 1/s (> 0 apart); the neighbourhood's are their shell-weighted means."""
    total = np.bincount(rows, w_c, m_count)
    safe = np.maximum(total, 1e-12)
    rate = np.bincount(rows, w_c * radial_c, m_count) / safe
    allowed = -STRAIN_RATE * np.bincount(rows, w_c * strain_c, m_count) / safe
    along = np.maximum(np.where(rate >= 0.0, allowed, -allowed), 0.0)
    speed = np.abs(rate)
    share = np.clip((speed - along) / np.maximum(speed, RATE_FLOOR), 0.0, 1.0)
    return share * np.minimum(total, 1.0)


def spaced_terms(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                 valid: np.ndarray, centroid: np.ndarray | None = None) -> SpacedTerms:
    """The shift, the approach velocity and the reference (M, 2f) of each agent
    (``centroid`` as in :func:`spaced`)."""
    f = law.dim
    cfg = law.spaced
    d = law.d
    m_count, q_count = valid.shape
    geo = neighbour_geometry(own, others, f)
    sight = valid & (geo.distance < law.b) & (geo.distance > 0.0)
    # the springs, the consensus and the membership weigh only the slots in sight within
    # the member radius (which contains the shell): computed there alone, as flat
    # indices into (M, Q), and zero elsewhere, as their formulas are there
    close = np.flatnonzero(sight & (geo.distance < (max(cfg.member_radius, cfg.shell)
                                                    + CLOSE_MARGIN) * d))
    distance_c = geo.distance.reshape(-1)[close]
    w_c = shell_weight(distance_c, d, cfg.shell_full, cfg.shell)
    w = _scattered(w_c, close, valid.shape)
    stretch_c = distance_c - d
    squeeze_c = np.minimum(stretch_c, 0.0)
    squeeze = _scattered(squeeze_c, close, valid.shape)
    scale = cfg.coordination
    attract = np.einsum("mq,mqf->mf", _scattered(w_c * (stretch_c - squeeze_c), close,
                                                 valid.shape), geo.unit) / scale
    # the dead zone is for agents in the lattice (a neighbour within shell_full d); one
    # with only faded springs (a loose flock at 1.1-1.3 d) pulls in full
    latticed = (w >= 1.0).any(axis=1)
    attract = np.where(latticed[:, None], dead_zone(attract, cfg.pull_tolerance * d), attract)
    shift = saturate(attract + np.einsum("mq,mqf->mf", squeeze, geo.unit), cfg.shift_limit * d)

    # coverage of the agents in sight beyond the full shell weight by the nearest
    # neighbours, computed at those slots alone (flat indices into (M, Q)): the approach
    # weight is 0 at every other slot
    beyond = np.flatnonzero(sight & (w < 1.0))
    beyond_rows = beyond // q_count
    distance_b = geo.distance.reshape(-1)[beyond]
    member = _scattered(shell_weight(distance_c, d, cfg.member_radius - cfg.member_fade,
                                     cfg.member_radius),
                        close, valid.shape)
    embedded = np.minimum(member.sum(axis=1), 1.0)
    embedded_b = embedded[beyond_rows]
    far_b = smoothstep_inplace((distance_b - FAR * law.c) / ((1.0 - FAR) * law.c))
    reach = (1.0 - embedded_b) + embedded_b * far_b
    coverage = _coverage(geo, sight, beyond, beyond_rows, reach > 0.0, d)
    weight_b = (1.0 - w.reshape(-1)[beyond]) * reach * smoothstep_inplace(1.0 - 2.0 * coverage)
    if cfg.link_radius > 0.0:
        # no agent is drawn across a bay or a hole of its own flock: not toward an agent
        # beyond one link that a chain of such links in its sight already joins it to
        link = cfg.link_radius * d
        asked = np.flatnonzero((weight_b > 0.0) & (distance_b >= link))
        if asked.size:
            rows_a, at = np.unique(beyond_rows[asked], return_inverse=True)
            slots_a = beyond[asked] - q_count * beyond_rows[asked]
            targets = np.zeros((rows_a.size, q_count), dtype=bool)
            targets[at, slots_a] = True
            joined = _joined(own, others, sight, geo.distance, rows_a, targets, link,
                             LINK_FADE * d)
            weight_b[asked] *= 1.0 - joined[at, slots_a]
    approach_weight = np.zeros(valid.shape)
    approach_weight.reshape(-1)[beyond] = weight_b
    speed = cfg.approach_speed * (1.0 - embedded) + cfg.embedded_approach_speed * embedded
    total = approach_weight.sum(axis=1)
    if cfg.arrival_gain > 0.0:
        # toward each drawing agent at its velocity plus the braking curve's speed, the
        # weights normalised as the reference's share: pulls that cancel hold the agent
        # with the agents round it instead of letting it coast
        share_b = np.minimum(cfg.arrival_gain * np.maximum(distance_b - d, 0.0)
                             / speed[beyond_rows], 1.0)
        toward = np.einsum("mq,mqf->mf", _scattered(weight_b * share_b, beyond, valid.shape),
                           geo.unit)
        # one velocity component at a time: the (M, Q) slices of a broadcast swarm's
        # others (stride 0 on M) sum far faster than the (M, Q, f) view, to the same bits
        follow = np.empty((m_count, f))
        for axis in range(f):
            follow[:, axis] = np.einsum("mq,mq->m", approach_weight, others[..., f + axis])
        approach = (speed[:, None] * toward + follow) / np.maximum(total, 1.0)[:, None]
        drawn = np.minimum(total, 1.0)
    else:
        gap = (distance_b - cfg.shell * d) / (cfg.approach_ramp * d)
        pull = saturate(np.einsum("mq,mqf->mf", _scattered(weight_b * smoothstep_inplace(gap),
                                                           beyond, valid.shape), geo.unit)
                        / np.maximum(total, 1.0)[:, None], 1.0)
        drawn = np.sqrt(np.einsum("mf,mf->m", pull, pull))
        approach = speed[:, None] * pull

    if law.goal is None:
        anchor = np.zeros((m_count, f))
    else:
        if centroid is None:
            seen = np.where(sight, cosine_fade((geo.distance / law.b - SIGHT_FULL)
                                               / (1.0 - SIGHT_FULL)), 0.0)
            centroid = (own[:, :f] + np.matmul(seen[:, None, :], others[..., :f])[:, 0]) / (
                1.0 + seen.sum(axis=1))[:, None]
            # the tolerance is for estimates that lean on neighbours; alone (holding, the
            # climb) an agent's estimate is its own position and it goes to the goal itself
            tolerance = cfg.goal_tolerance * d * np.minimum(seen.sum(axis=1), 1.0)
        else:
            tolerance = 0.0  # agreed estimates do not press the lattice: no tolerance
        to_goal = dead_zone(law.goal[None, :f] - centroid, tolerance)
        anchor = law.goal[None, f:] + cfg.approach_speed * saturate(
            to_goal / (cfg.goal_ramp * d), 1.0)
    v_own = own[:, f:]
    rows, slots = np.divmod(close, q_count)
    closing = np.zeros((f, m_count * q_count))
    closing[:, close] = (others[rows, slots, f:] - own[rows, f:]).T
    consensus = np.einsum("mq,fmq->mf", w, closing.reshape(f, m_count, q_count)) / scale
    if cfg.strain_brake > 0.0 and law.goal is None:
        # the expansion of a dense start (aggregation): an agent pushed by two or more
        # neighbours moves without the damping toward rest, and a neighbourhood that
        # expands on once its spacing no longer calls for it is braked by its mean
        # velocity (an agent moving against still neighbours is not)
        pushed_c = 1.0 - smoothstep_inplace((distance_c / d - (1.0 - 2.0 * PUSH_BAND))
                                            / PUSH_BAND)
        pushed = np.bincount(rows, pushed_c, m_count)
        relieved = np.clip(pushed - (CROWD - 1.0), 0.0, 1.0)
        near = np.full(m_count * q_count, np.inf)
        near[close] = distance_c
        free = smoothstep_inplace((near.reshape(m_count, q_count).min(axis=1, initial=np.inf) / d
                                   - (1.0 - 2.0 * PUSH_BAND)) / PUSH_BAND)
        closing_c = closing[:, close]
        units_c = geo.unit.transpose(2, 0, 1).reshape(f, -1)[:, close]  # the (f, M, Q) storage
        radial_c = np.einsum("fc,fc->c", units_c, closing_c) / distance_c
        brake = cfg.strain_brake * free * _strain_share(rows, w_c, stretch_c / d, radial_c,
                                                        m_count)
        neighbours_mean = v_own + consensus * (scale / np.maximum(w.sum(axis=1), 1e-12)
                                               )[:, None]
        velocity = (v_own + consensus
                    + (cfg.anchor / scale * (1.0 - relieved))[:, None] * (anchor - v_own)
                    + (brake / scale)[:, None] * (anchor - neighbours_mean))
    else:
        velocity = v_own + consensus + cfg.anchor / scale * (anchor - v_own)
    if cfg.local_anchor > 0.0:
        # (v_i + sum_j w_j v_j) / (1 + sum_j w_j), from the consensus sum
        local_mean = v_own + consensus * (scale / (1.0 + w.sum(axis=1)))[:, None]
        velocity += cfg.local_anchor / scale * (anchor - local_mean)
    velocity = (1.0 - drawn)[:, None] * velocity + approach
    if law.obstacles.count:
        push, velocity = steer(own[:, :f], velocity, law.obstacles, OBSTACLE_REACH * d,
                               OBSTACLE_LOOK * d)
        shift = saturate(shift + push, cfg.shift_limit * d)
    reference = np.concatenate([own[:, :f] + shift, velocity], axis=1)
    return SpacedTerms(shift, approach, reference, approach_weight)
