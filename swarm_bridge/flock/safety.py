"""The safety filter: decentralised barrier certificates for double integrators.

Wang, Ames and Egerstedt, "Safety barrier certificates for collisions-free multirobot
systems", IEEE T-RO 33(3), 2017. Every agent i solves its own small QP each tick::

    min_u |u - u_nom|^2   s.t.   pairwise barriers (i's share),  speed barrier,
                                 geofence barriers,  u inside a polygon of radius a

and nothing else: its rows use only its own state and the states it measured of its
neighbours, so the filter is exactly as decentralised as the strategies. Frame: swarm
ENU, positions in m, velocities in m/s, commands in m/s^2.

Pairwise barrier (their eq. 13), with ``dp = p_i - p_j``, ``dv = v_i - v_j``, the
distance kept ``D = Ds + margin`` and the braking acceleration ``alpha`` that every
agent can apply in any direction::

    h_ij = sqrt(2 (alpha_i + alpha_j) (|dp| - D)) + dp.dv / |dp|

``h_ij >= 0`` means the pair can still stop before D by braking together. The
certificate ``dh_ij/dt >= -gamma h_ij^3`` is linear in ``(u_i, u_j)``::

    -dp.(u_i - u_j) / |dp| <= b_ij = gamma h^3 + (alpha_i + alpha_j) (dp.dv/|dp|) / sqrt(..)
                                     + (|dv|^2 - (dp.dv/|dp|)^2) / |dp|

Decentralised split: where ``b_ij >= 0`` (an allowance) agent i takes the share
``alpha_i / (alpha_i + alpha_j) = 1/2`` of it (their eq. 15), ``-n_ij^T u_i <= b_ij / 2``
with ``n_ij = dp / |dp|``, and j the mirrored half. Where ``b_ij < 0`` (a demand: the
pair must push apart) each agent takes all of it, ``-n_ij^T u_i <= b_ij``: both rows
together still certify the pair (their sum is ``2 b_ij <= b_ij``), and so does either
one alone, so that a pair stays certified when one of its agents is squeezed between
neighbours and cannot meet its own rows. Each agent can deliver the full demand at the
boundary (``alpha_i + alpha_j = 2 alpha``) because the barriers assume ``alpha =
brake_ratio x`` the bound's inscribed radius, 1/2 by default. The margin (0.25 m)
absorbs what the 20 Hz zero-order hold and squeezed ticks lose. States known only up to
an error (the live agent's, of some age) come with a per-slot
:class:`~swarm_bridge.flock.stale.SlotMargin`: the pairwise barriers are then those of
the worst state within it (nearer, closing faster); without one (the numerical
simulator) the states are exact.

Static barriers of the same form keep each agent inside the geofence (a box and/or a
circle, horizontal), outside every obstacle (a vertical cylinder, see
:mod:`swarm_bridge.flock.obstacles`: one row per obstacle, keeping ``margin`` from its
surface) and, in a 3-D flock, between the altitude bounds (``swarm.min_altitude`` and
``swarm.max_altitude``: a floor and a ceiling, flat walls on the up axis, each kept
``margin`` away, so that the held command of a 20 Hz tick does not carry an agent
through one); the speed barrier is the first-order ``d/dt (V^2 - |v|^2) >=
-gamma_v (V^2 - |v|^2)``. The acceleration bound is the regular polygon with ``sides``
vertices on the circle of radius ``a`` (for f = 3: that polygon scaled by 1/sqrt(2)
horizontally and ``|u_z| <= a / sqrt(2)``), so the filtered command never exceeds ``a``
in norm; its inscribed radius is the acceleration available in every direction.

Where the nominal command already satisfies every row and ``|u| <= a`` it is returned
untouched (it is then the QP's unique optimum), so only agents near a constraint cost a
solve. Those agents' QPs are independent; they are stacked into one block-diagonal
problem for a single Clarabel call (the same optimum, agent by agent, as solving them
one at a time; the live agent solves its own, M = 1). A planar flock's QPs are first
solved exactly without a solver call (:mod:`swarm_bridge.flock.planar_qp`: the
projection onto a polygon among a few candidate points, certified by its KKT
conditions; Clarabel, the solver of record, takes every QP that path cannot certify and
the tests check the path against it). An agent whose QP is infeasible
(barriers that no bounded command meets at once, e.g. squeezed between two approaching
neighbours) takes the defined fallback, the best braking command it has: the command
inside the bound that violates its worst row least (an exact L-infinity relaxation, which
equals the QP's optimum whenever that exists), counted in :class:`FilterStats`
``infeasible``. A solver failure gives the plain brake ``-v`` limited to alpha (counted
in ``failed``); non-finite inputs never produce a non-finite command.

Known limit, measured by ``swarm-bridge bench flock``: a decentralised filter cannot
always save a strategy that drives a whole dense swarm into itself at speed (the paper's
``average`` with N >= 20): many agents are squeezed at once and the fallback then only
limits the damage.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from swarm_bridge.flock.geometry import relative
from swarm_bridge.flock.obstacles import Cylinders, surface_geometry
from swarm_bridge.flock.params import FlockConfig, SafetyConfig
from swarm_bridge.flock.planar_qp import planar_qp
from swarm_bridge.flock.stale import SlotMargin

if TYPE_CHECKING:  # imported where a QP is stacked (or by load_solver): a simulation
    import scipy.sparse as sp  # whose QPs all take the exact planar path never loads scipy

MIN_GAP = 1e-3
"""m: |dp| - Ds (and fence clearance) is clamped to at least this in the square root."""
TOLERANCE = 1e-9
"""m/s^2: slack with which the nominal command counts as satisfying a row."""
REACH_SLACK = 1e-6
"""Relative slack of :func:`pair_reach`, far above the rounding of the rows."""


def pair_reach(speed: np.ndarray, distance: float, both: float, gamma: float,
               max_accel: float) -> np.ndarray:
    """The distance (m) beyond which a pairwise row never binds, for relative speeds up
    to ``speed`` (m/s, any shape): there its h is >= ``max_accel``, so the filter drops
    the row (a unit normal times a command inside ``|u| <= a`` is at most a), and the
    row need not be computed. ``distance`` is the distance kept D (Ds + margin, m),
    ``both`` the braking acceleration alpha_i + alpha_j (m/s^2), ``gamma`` the barrier
    gain (s/m^2).

    Proof. With ``r = sqrt(2 both max(rho - D, MIN_GAP))``, ``s = dp.dv / |dp|`` and
    ``w = |dv|`` the row's right-hand side is ``b = gamma (r + s)^3 + both s / r +
    (w^2 - s^2)_+ / rho``. The last term is >= 0, ``gamma (r + s)^3 + both s / r``
    increases with s (derivative ``3 gamma (r + s)^2 + both / r > 0``) and ``s >= -w``
    (Cauchy-Schwarz), so ``b >= L(r, w) = gamma (r - w)^3 - both w / r``, which grows
    with r and falls with w. Let ``T = 2 a (1 + REACH_SLACK)``, ``w <= W = speed``,
    ``r_lo = W + (T / gamma)^(1/3)`` and ``r_up = W + ((T + both W / r_lo) / gamma)^(1/3)``
    (>= r_lo). Then ``L(r_up, W) = T + both W / r_lo - both W / r_up >= T``. A pair at
    ``rho >= D + r_up^2 / (2 both)`` (the returned distance; then rho - D > MIN_GAP)
    has ``r >= r_up``, so ``b >= L(r, w) >= L(r_up, W) >= T > 0``: the row is the
    allowance ``h = b / 2 >= a (1 + REACH_SLACK)``. The slack is far above the rounding
    of the computed row (1e-13 relative).

    At the defaults (gamma 0.01 s/m^2, a = 5 m/s^2, alpha 2.45 m/s^2, D = 6.25 m) the
    reach is 16.4 m at rest, 35 m at 6 m/s and 59 m at 12 m/s.
    """
    target = 2.0 * max_accel * (1.0 + REACH_SLACK)
    low = speed + np.cbrt(target / gamma)
    high = speed + np.cbrt((target + both * speed / low) / gamma)
    return distance + high * high / (2.0 * both)


@dataclass
class FilterStats:
    """Counters of one filter since it was built (mutable; one per process).

    ``agent_ticks``: agent commands filtered; ``modified``: how many of those needed a QP
    (a barrier or the bound was active); ``infeasible``: how many of those QPs had no
    solution, so that the agent took the fallback (the bounded command that violates its
    worst barrier least); ``failed``: agents whose solver call failed and who braked
    instead; ``invalid``: agents whose own state or nominal command was not finite;
    ``exact``: how many of those QPs the exact planar path solved (no solver call);
    ``solves``: solver calls; ``seconds``: wall time spent in the filter and
    ``solve_seconds`` the part of it in building and solving QPs (s).
    """

    agent_ticks: int = 0
    modified: int = 0
    infeasible: int = 0
    failed: int = 0
    invalid: int = 0
    exact: int = 0
    solves: int = 0
    seconds: float = 0.0
    solve_seconds: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """The counters as a JSON-ready dict."""
        return dataclasses.asdict(self)


def polygon_bound(dim: int, accel: float, sides: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Half-spaces ``normals @ u <= offsets`` of the polytope inside the ball of radius accel.

    Returns ``normals`` (S, dim), ``offsets`` (S,) in m/s^2, and the inscribed radius
    ``alpha`` (m/s^2): the acceleration available in every direction.
    """
    angles = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    inscribed = accel * math.cos(math.pi / sides)
    if dim == 2:
        return ring, np.full(sides, inscribed), inscribed
    horizontal = accel / math.sqrt(2.0)
    normals = np.concatenate([
        np.concatenate([ring, np.zeros((sides, 1))], axis=1),
        np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]),
    ])
    offsets = np.concatenate([np.full(sides, horizontal * math.cos(math.pi / sides)),
                              np.full(2, horizontal)])
    return normals, offsets, horizontal * math.cos(math.pi / sides)


@dataclass(frozen=True, eq=False)
class SafetyFilter:
    """The per-agent barrier-certificate QP, for a batch of M agents (M = 1 live).

    Attributes
    ----------
    dim : flock dimension f.
    distance : safety distance Ds, m.
    max_accel : norm bound a of the filtered command, m/s^2.
    speed_limit : speed barrier V, m/s (inf: off).
    gamma : pairwise and geofence barrier gain, s/m^2; ``gamma_speed`` 1/s.
    box : ENU geofence box ``(east_min, east_max, north_min, north_max)``, m, or None.
    circle : ENU geofence circle ``(east, north, radius)``, m, or None.
    obstacles : vertical cylinders ``(east, north, radius)``, m, to stay out of.
    altitudes : ``(floor, ceiling)``, m ENU up, to stay between (f = 3), or None.
    sides : polygon sides of the acceleration bound; ``brake_ratio`` the share of its
        inscribed radius that the barriers assume for braking.
    margin : extra distance the pairwise barriers keep beyond Ds, m.
    solver : ``"clarabel"`` (direct, batched) or any :mod:`qpsolvers` solver name.
    stats : the counters (:class:`FilterStats`), shared by every caller of this filter.
    """

    dim: int
    distance: float
    max_accel: float
    speed_limit: float = math.inf
    gamma: float = 0.01
    gamma_speed: float = 1.0
    box: tuple[float, float, float, float] | None = None
    circle: tuple[float, float, float] | None = None
    obstacles: tuple[tuple[float, float, float], ...] = ()
    altitudes: tuple[float, float] | None = None
    sides: int = 16
    brake_ratio: float = 0.5
    margin: float = 0.25
    solver: str = "clarabel"
    stats: FilterStats = field(default_factory=FilterStats)

    def __post_init__(self) -> None:
        if self.altitudes is not None and self.dim != 3:
            raise ValueError("altitude bounds need a 3-D flock (dim = 3)")
        normals, offsets, alpha = polygon_bound(self.dim, self.max_accel, self.sides)
        object.__setattr__(self, "_normals", normals)
        object.__setattr__(self, "_offsets", offsets)
        object.__setattr__(self, "_alpha", self.brake_ratio * alpha)
        object.__setattr__(self, "_cylinders", Cylinders.of(self.obstacles))

    @property
    def alpha(self) -> float:
        """Braking acceleration (m/s^2) the barriers assume: brake_ratio x inscribed radius."""
        return float(self._alpha)  # type: ignore[attr-defined]

    @classmethod
    def from_sections(cls, safety: SafetyConfig, flock: FlockConfig, dim: int,
                      obstacles: tuple[tuple[float, float, float], ...] = (),
                      altitudes: tuple[float, float] | None = None) -> SafetyFilter:
        """Build from ``[safety]`` (Ds = d/2 and a = flock.max_accel where given as 0) for
        a flock of dimension ``dim``, with the obstacles ``(east, north, radius)``, m, and
        a 3-D flock's altitude bounds ``(floor, ceiling)``, m (``Config.altitude_bounds``)."""
        return cls(
            dim=dim,
            distance=safety.safety_distance(flock),
            max_accel=safety.max_accel or flock.max_accel,
            speed_limit=safety.speed_limit,
            gamma=safety.gamma,
            gamma_speed=safety.gamma_speed,
            box=safety.geofence_box,
            circle=safety.geofence_circle,
            obstacles=obstacles,
            altitudes=altitudes,
            sides=safety.sides,
            brake_ratio=safety.brake_ratio,
            margin=safety.margin,
            solver=safety.solver,
        )

    # ------------------------------------------------------------------ constraints
    def constraints(self, own: np.ndarray, others: np.ndarray, valid: np.ndarray,
                    margin: SlotMargin | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The safety rows ``G[m] @ u_m <= h[m]`` of each agent (accel bound excluded).

        Parameters
        ----------
        own : (M, 2f) agent states; others (M, Q, 2f) neighbour states; valid (M, Q).
        margin : per slot, how far the true states may be from these (states of some age,
            :mod:`swarm_bridge.flock.stale`): the pairwise barriers certify the worst
            state within it. None: the states are exact.

        Returns
        -------
        G : (M, C, f) row normals (unit vectors); h : (M, C) right-hand sides, m/s^2.
            Rows implied by ``|u| <= a`` (``h >= a``) or not applicable are ``+inf``.
            The Q pairwise rows come first (one per slot), then the agent's own rows
            (:meth:`_own_rows`). The filter itself works on the few rows that can bind
            (:meth:`_pair_rows`), not on this dense form.
        """
        f = self.dim
        m_count, q_count = valid.shape
        near, normal_n, h_n = self._pair_rows(own, others, valid, margin)
        normal = np.zeros((f, m_count * q_count))
        normal[:, near] = normal_n
        h_rows = np.full(m_count * q_count, np.inf)
        h_rows[near] = h_n
        G_own, h_own = self._own_rows(own)
        # (M, C, f) as a view of (f, M, C): the einsums over the rows stay contiguous
        G = np.concatenate([normal.reshape(f, m_count, q_count), G_own.transpose(2, 0, 1)],
                           axis=2).transpose(1, 2, 0)
        h = np.concatenate([h_rows.reshape(m_count, q_count), h_own], axis=1)
        return G, np.where(h >= self.max_accel, np.inf, h)

    def _pair_rows(self, own: np.ndarray, others: np.ndarray, valid: np.ndarray,
                   margin: SlotMargin | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairwise rows that can bind, as flat vectors: their flat indices (n,) into
        (M, Q), ascending, their normals (f, n) and right-hand sides (n,), m/s^2 (a row
        with ``h >= a`` is among them where it is within reach; the other slots' rows
        are ``+inf``). Arguments as in :meth:`constraints`."""
        f = self.dim
        alpha = self.alpha
        # -dp and -dv (p_j - p_i, v_j - v_i), component-major (f, M, Q): the row normal
        # -n_ij = -dp / |dp| and the products below are the same numbers, computed over
        # contiguous rows of slots
        away = relative(own, others, 0, f).transpose(2, 0, 1)
        closing = relative(own, others, f, f).transpose(2, 0, 1)
        rho2 = np.einsum("fmq,fmq->mq", away, away)
        dv2 = np.einsum("fmq,fmq->mq", closing, closing)
        both = 2.0 * alpha
        # only the rows that can bind are computed (as flat vectors): beyond the reach of
        # each agent's fastest neighbour h >= a (pair_reach), the row would be dropped;
        # with margins (states of some age) every row is computed
        candidates = valid & (rho2 > 0.0)
        if margin is None:
            fastest = np.sqrt(np.where(valid, dv2, 0.0).max(axis=1, initial=0.0))
            # a single agent's as a Python float: numpy's cost per call on arrays of one
            # exceeds the formula's
            if fastest.size == 1:
                candidates &= rho2 < pair_reach(float(fastest[0]), self.distance + self.margin,
                                                both, self.gamma, self.max_accel) ** 2
            else:
                reach = pair_reach(fastest, self.distance + self.margin, both, self.gamma,
                                   self.max_accel)
                candidates &= rho2 < (reach * reach)[:, None]
        near = np.flatnonzero(candidates)
        away_n, closing_n = away.reshape(f, -1)[:, near], closing.reshape(f, -1)[:, near]
        rho_n, dv2_n = np.sqrt(rho2.reshape(-1)[near]), dv2.reshape(-1)[near]
        normal_n = away_n / rho_n
        pv = np.einsum("fk,fk->k", normal_n, closing_n)
        gap = rho_n - self.distance - self.margin
        bend = np.maximum(dv2_n - pv**2, 0.0) / rho_n
        if margin is not None:
            slots = SlotMargin(np.broadcast_to(margin.distance, rho2.shape).reshape(-1)[near],
                               np.broadcast_to(margin.speed, rho2.shape).reshape(-1)[near])
            gap, pv, bend = slots.worst_case(gap, pv, dv2_n, rho_n)
        root = np.sqrt(2.0 * both * np.maximum(gap, MIN_GAP))
        h_pair = root + pv
        rhs = self._kappa(h_pair) + both * pv / root + bend
        return near, normal_n, np.where(rhs >= 0.0, 0.5 * rhs, rhs)

    def _own_rows(self, own: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rows of the agent alone, G (M, S, f) and h (M, S), m/s^2 (``+inf`` where
        not applicable): the speed barrier, the geofence, the altitude bounds and the
        obstacles, in this order; S = 0 without any of them."""
        f = self.dim
        p, v = own[:, :f], own[:, f:]
        rows_G: list[np.ndarray] = []
        rows_h: list[np.ndarray] = []
        speed = np.sqrt(np.einsum("mf,mf->m", v, v))
        if math.isfinite(self.speed_limit):
            moving = speed > 0.0
            unit_v = v / np.where(moving, speed, 1.0)[:, None]
            h_speed = self.gamma_speed * (self.speed_limit**2 - speed**2) / (
                2.0 * np.where(moving, speed, 1.0))
            rows_G.append(unit_v[:, None, :])
            rows_h.append(np.where(moving, h_speed, np.inf)[:, None])

        walls: list[tuple[np.ndarray, np.ndarray]] = []  # (outward unit e (M, f), clearance)
        if self.box is not None:
            e0, e1, n0, n1 = self.box
            for axis, sign, bound in ((0, 1.0, e1), (0, -1.0, e0), (1, 1.0, n1), (1, -1.0, n0)):
                e = np.zeros((own.shape[0], f))
                e[:, axis] = sign
                walls.append((e, sign * (bound - p[:, axis])))
        if self.altitudes is not None:
            floor, ceiling = self.altitudes
            for sign, bound in ((1.0, ceiling), (-1.0, floor)):
                e = np.zeros((own.shape[0], f))
                e[:, 2] = sign
                walls.append((e, sign * (bound - p[:, 2]) - self.margin))
        for e, clearance in walls:
            G_w, h_w = self._static_row(e, clearance, v, centripetal=None)
            rows_G.append(G_w[:, None, :])
            rows_h.append(h_w[:, None])
        if self.circle is not None:
            ce, cn, radius = self.circle
            rel = np.zeros_like(p)
            rel[:, :2] = p[:, :2] - np.array([ce, cn])
            r = np.sqrt(np.einsum("mf,mf->m", rel, rel))
            inside = r > 0.0
            e = rel / np.where(inside, r, 1.0)[:, None]
            G_c, h_c = self._static_row(e, radius - r, v,
                                        centripetal=_tangential_sq(e, v) / np.where(inside, r, 1.0))
            rows_G.append(G_c[:, None, :])
            rows_h.append(np.where(inside, h_c, np.inf)[:, None])
        cylinders: Cylinders = self._cylinders  # type: ignore[attr-defined]
        if cylinders.count:
            surface = surface_geometry(p, cylinders)
            off_axis = surface.axis_distance > 0.0
            e = -surface.normal
            v_o = np.broadcast_to(v[:, None, :], e.shape)
            bend = _tangential_sq(e, v_o) / np.where(off_axis, surface.axis_distance, 1.0)
            G_o, h_o = self._static_row(e, surface.clearance - self.margin, v_o, centripetal=-bend)
            rows_G.append(G_o)
            rows_h.append(np.where(off_axis, h_o, np.inf))

        if not rows_G:
            return np.zeros((own.shape[0], 0, f)), np.zeros((own.shape[0], 0))
        # (M, S, f) as a view of (f, M, S), as the pairwise rows' storage
        G = np.concatenate([rows.transpose(2, 0, 1) for rows in rows_G], axis=2).transpose(1, 2, 0)
        return G, np.concatenate(rows_h, axis=1)

    def _kappa(self, h: np.ndarray) -> np.ndarray:
        """The class-K function of the certificate ``dh/dt >= -gamma h^3``, m/s^2."""
        return self.gamma * h**3

    def _static_row(self, e: np.ndarray, clearance: np.ndarray, v: np.ndarray,
                    centripetal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """``e @ u <= h`` keeping ``clearance`` (m, along -e) >= 0 with the braking alpha.

        Shapes (..., f) for ``e`` and ``v``, (...) for the rest. ``centripetal`` is
        ``de/dt . v`` (m/s^2: the tangential speed squared over the radius of a curved
        surface, positive where the surface bends toward the agent, as inside a circle;
        negative outside a cylinder), or None for a flat wall.
        """
        alpha = self.alpha
        rate = -np.einsum("...f,...f->...", e, v)
        root = np.sqrt(2.0 * alpha * np.maximum(clearance, MIN_GAP))
        barrier = root + rate
        rhs = self._kappa(barrier) + alpha * rate / root
        if centripetal is not None:
            rhs = rhs - centripetal
        return e, rhs

    # ------------------------------------------------------------------ filtering
    def __call__(self, own: np.ndarray, others: np.ndarray, valid: np.ndarray,
                 nominal: np.ndarray, margin: SlotMargin | None = None) -> np.ndarray:
        """Filtered commands (M, f) in m/s^2, swarm ENU; rows untouched where nothing binds.

        Parameters
        ----------
        own : (M, 2f) agent states ``[p; v]``.
        others : (M, Q, 2f) neighbour states; valid (M, Q) which slots hold one.
        nominal : (M, f) the limited command of the strategy.
        margin : optional per-slot margins of states known only up to their age
            (:meth:`constraints`).

        A neighbour slot with a non-finite value counts as empty; an agent whose own
        state or nominal command is not finite gets a zero command (counted in
        ``invalid``). The result is always finite and inside the bound.
        """
        started = time.perf_counter()
        stats = self.stats
        good = np.isfinite(own).all(axis=1) & np.isfinite(nominal).all(axis=1)
        valid = valid & _finite_column(others, 0)
        for column in range(1, others.shape[2]):  # a column at a time: (M, Q) rows, not 2f
            valid &= _finite_column(others, column)
        if not good.all():
            stats.invalid += int(np.count_nonzero(~good))
            own = np.where(good[:, None], own, 0.0)
            nominal = np.where(good[:, None], nominal, 0.0)
        # the rows of constraints() as flat vectors: the pairwise ones that can bind (a
        # few of the Q slots) and the agent's own. The activity test needs no "h >= a"
        # rule: a unit normal times a command within the bound never exceeds such a row,
        # and a command beyond it is active anyway
        near, normal_n, h_n = self._pair_rows(own, others, valid, margin)
        rows = near // valid.shape[1]
        G_own, h_own = self._own_rows(own)
        active = np.sqrt(np.einsum("mf,mf->m", nominal, nominal)) > self.max_accel * (1 + 1e-12)
        active[rows[np.einsum("fk,fk->k", normal_n, nominal.T[:, rows]) > h_n + TOLERANCE]] = True
        if h_own.shape[1]:
            active |= (np.einsum("msf,mf->ms", G_own, nominal) > h_own + TOLERANCE).any(axis=1)
        out = nominal.copy()
        index = np.flatnonzero(active)
        if index.size:
            solve_started = time.perf_counter()
            G, h = _active_rows(index, own.shape[0], rows, normal_n, h_n, G_own[index],
                                h_own[index], self.max_accel)
            out[index] = self._solve(G, h, nominal[index], own[index])
            stats.solve_seconds += time.perf_counter() - solve_started
        stats.agent_ticks += own.shape[0]
        stats.modified += int(index.size)
        stats.seconds += time.perf_counter() - started
        return out

    def _solve(self, G: np.ndarray, h: np.ndarray, nominal: np.ndarray,
               own: np.ndarray) -> np.ndarray:
        """Solve the QPs of the K active agents; count the fallbacks.

        ``G`` (K, R, f) and ``h`` (K, R) are each agent's finite rows first, padded as
        :func:`finite_rows` makes them. A planar flock's QPs with solver ``clarabel`` are
        first solved exactly by :func:`~swarm_bridge.flock.planar_qp.planar_qp` (the
        projection onto a polygon, certified by its KKT conditions; the tests check it
        against Clarabel); the others (f = 3, no certified optimum: infeasible or
        degenerate) go to the solver in one call, as all of them do with any other solver.
        """
        f = self.dim
        normals, offsets = self._normals, self._offsets  # type: ignore[attr-defined]
        u = np.empty_like(nominal)
        rest = np.arange(nominal.shape[0])
        if f == 2 and self.solver == "clarabel":
            K, R = h.shape
            G_all = np.empty((K, R + offsets.size, f))
            G_all[:, :R] = G
            G_all[:, R:] = normals
            h_all = np.empty((K, R + offsets.size))
            h_all[:, :R] = h
            h_all[:, R:] = offsets
            u, solved = planar_qp(G_all, h_all, nominal)
            self.stats.exact += int(np.count_nonzero(solved))
            rest = np.flatnonzero(~solved)
            if not rest.size:
                return u
            # the unsolved agents' rows, padded to the most of them (as finite_rows of
            # their rows alone: a finite row's normal is a unit vector, padding is zero)
            G, h = G[rest], h[rest]
            used = int(np.count_nonzero(np.any(G != 0.0, axis=(0, 2))))
            G, h = G[:, :used], h[:, :used]
        P, q, A, b = stacked_qp(G, h, normals, offsets, nominal[rest])
        x = _solve_stacked(self.solver, P, q, A, b)
        self.stats.solves += 1
        if x is None or not np.all(np.isfinite(x)):
            self.stats.failed += rest.size
            u[rest] = self._brake(own[rest, f:])
            return u
        blocks = x.reshape(rest.size, f + 1)
        u[rest], slack = blocks[:, :f], blocks[:, f]
        self.stats.infeasible += int(np.count_nonzero(slack > INFEASIBLE))
        return u

    def _brake(self, velocity: np.ndarray) -> np.ndarray:
        """``-v`` (1/s) limited to the braking acceleration: the last-resort command (K, f)."""
        speed = np.sqrt(np.einsum("kf,kf->k", velocity, velocity))
        return -velocity * np.minimum(1.0, self.alpha / np.maximum(speed, 1e-12))[:, None]


def _finite_column(others: np.ndarray, column: int) -> np.ndarray:
    """Which of ``others[..., column]`` (M, Q) are finite, neighbour states (M, Q, S); where
    every agent sees the same states (a swarm's (Q, S) broadcast to (M, Q, S), stride 0
    on M, as :func:`~swarm_bridge.flock.law.swarm_command` passes them), tested once,
    (1, Q)."""
    if others.shape[0] > 1 and others.strides[0] == 0:
        return np.isfinite(others[0, :, column])[None, :]
    return np.isfinite(others[..., column])


def _tangential_sq(e: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Squared horizontal speed (m^2/s^2) of ``v`` (..., f) across the unit normals ``e``."""
    along = np.einsum("...f,...f->...", e, v)
    return np.maximum(np.einsum("...f,...f->...", v[..., :2], v[..., :2]) - along**2, 0.0)


def _active_rows(index: np.ndarray, m_count: int, rows: np.ndarray, normal: np.ndarray,
                 h: np.ndarray, G_own: np.ndarray, h_own: np.ndarray,
                 max_accel: float) -> tuple[np.ndarray, np.ndarray]:
    """The finite rows of the K agents ``index`` (K,) among M = ``m_count``, laid out as
    :func:`finite_rows` lays out those of :meth:`SafetyFilter.constraints` (each agent's
    in their order, then padding): G (K, R, f), h (K, R).

    ``rows`` (n,) are the agents of the pairwise rows (ascending), ``normal`` (f, n) and
    ``h`` (n,) those rows; ``G_own`` (K, S, f) and ``h_own`` (K, S) the agents' own rows.
    The finite rows are those of ``h < max_accel`` (the bound implies the others).
    """
    K = index.size
    f = normal.shape[0]
    rank = np.full(m_count, -1)
    rank[index] = np.arange(K)
    agent = rank[rows]
    take = (agent >= 0) & (h < max_accel) & (h > -np.inf)
    agent = agent[take]
    count = np.bincount(agent, minlength=K)
    position = np.arange(agent.size) - (np.cumsum(count) - count)[agent]
    finite_own = (h_own < max_accel) & (h_own > -np.inf)
    total = count + finite_own.sum(axis=1)
    width = int(total.max()) if K else 0
    G = np.zeros((K, width, f))
    h_k = np.full((K, width), UNUSED_RHS)
    G[agent, position] = normal[:, take].T
    h_k[agent, position] = h[take]
    if finite_own.any():
        k, s = np.nonzero(finite_own)
        at = count[k] + np.cumsum(finite_own, axis=1)[k, s] - 1
        G[k, at] = G_own[k, s]
        h_k[k, at] = h_own[k, s]
    return G, h_k


RELAX_WEIGHT = 1e4
"""s/m: weight of the L-infinity slack; exact penalty (the hard optimum) when feasible."""
INFEASIBLE = 1e-6
"""m/s^2: a slack above this means the hard QP was infeasible (the fallback acted)."""
UNUSED_RHS = 1.0
"""m/s^2: right-hand side of a padding row (all-zero normal), trivially satisfied."""


def finite_rows(G: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite rows of each agent first, in their order: ``G`` (K, R, f) and ``h``
    (K, R) with R the most finite rows of any agent, padded with all-zero normals and
    the right-hand side :data:`UNUSED_RHS` (trivially satisfied)."""
    finite = np.isfinite(h)
    rows = int(finite.sum(axis=1).max()) if finite.size else 0
    order = np.argsort(~finite, axis=1, kind="stable")[:, :rows]
    agent = np.arange(h.shape[0])[:, None]
    keep = finite[agent, order]
    G_k = np.where(keep[..., None], G[agent, order], 0.0)
    h_k = np.where(keep, h[agent, order], UNUSED_RHS)
    return G_k, h_k


def stacked_qp(G: np.ndarray, h: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
               nominal: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix,
                                             np.ndarray]:
    """K independent per-agent QPs as one ``min 1/2 x'Px + q'x  s.t.  A x <= b``.

    Variables, agent by agent: its command u_k (f, m/s^2) and one slack t_k >= 0. Agent
    k's safety rows are ``G_k u_k - t_k <= h_k``, its bound rows ``normals u_k <=
    offsets`` (hard). Minimising ``1/2 |u_k - u_nom_k|^2 + RELAX_WEIGHT t_k`` gives the
    exact QP optimum when it is feasible (t_k = 0), and otherwise the bounded command
    that violates its worst barrier least: the best braking command available (the
    defined fallback). ``A`` is block diagonal (agents never share a variable), built
    directly in CSC form; rows with ``h = inf`` are dropped, or padded with all-zero rows
    where agents have different numbers of active rows.
    """
    import scipy.sparse as sp

    K, f = nominal.shape
    G_k, h_k = finite_rows(G, h)
    rows = h_k.shape[1]
    S = normals.shape[0]
    m = rows + S + 1
    block = np.zeros((K, m, f + 1))
    block[:, :rows, :f] = G_k
    block[:, :rows, f] = -1.0
    block[:, rows:rows + S, :f] = normals
    block[:, m - 1, f] = -1.0
    data = block.transpose(0, 2, 1).reshape(-1)
    indices = (np.arange(m)[None, None, :] + (m * np.arange(K))[:, None, None]).repeat(
        f + 1, axis=1).reshape(-1)
    indptr = np.arange(K * (f + 1) + 1) * m
    A = sp.csc_matrix((data, indices, indptr), shape=(K * m, K * (f + 1)))
    b = np.concatenate([h_k, np.broadcast_to(offsets, (K, S)), np.zeros((K, 1))],
                       axis=1).reshape(-1)
    is_u = np.tile(np.arange(f + 1) < f, K)
    p_indptr = np.concatenate([[0], np.cumsum(is_u)])
    P = sp.csc_matrix((np.ones(K * f), np.flatnonzero(is_u), p_indptr),
                      shape=(K * (f + 1), K * (f + 1)))
    q = np.concatenate([-nominal, np.full((K, 1), RELAX_WEIGHT)], axis=1).reshape(-1)
    return P, q, A, b


def load_solver(solver: str) -> None:
    """Import what a QP at the solver needs (scipy.sparse and ``clarabel``, or
    ``qpsolvers`` for another solver name) now, not at the first QP that needs it: that
    import takes a third of a CPU-second, which a live agent's tick cannot wait for. The
    numerical simulator, with no deadline, leaves it to that QP
    (:meth:`~swarm_bridge.flock.law.FlockLaw.from_sections`)."""
    importlib.import_module("scipy.sparse")
    importlib.import_module("clarabel" if solver == "clarabel" else "qpsolvers")


def _solve_stacked(solver: str, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix,
                   b: np.ndarray) -> np.ndarray | None:
    """The stacked QP's solution x, or None where the solver reports a failure.

    ``clarabel`` is called directly (its Python API, no conversion layer); any other
    name goes through :func:`qpsolvers.solve_qp`.
    """
    if solver == "clarabel":
        import clarabel

        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solution = clarabel.DefaultSolver(P, q, A, b, [clarabel.NonnegativeConeT(A.shape[0])],
                                          settings).solve()
        if solution.status not in (clarabel.SolverStatus.Solved,
                                   clarabel.SolverStatus.AlmostSolved):
            return None
        return np.asarray(solution.x, dtype=float)
    import qpsolvers

    x = qpsolvers.solve_qp(P, q, A, b, solver=solver)
    return None if x is None else np.asarray(x, dtype=float)
