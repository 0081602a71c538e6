"""The exact optimum of small planar QPs, ``min |u - u_nom|^2  s.t.  G u <= h`` (u in R^2).

The safety filter's QP of a planar flock (f = 2) projects the nominal command onto a
convex polygon: a few barrier rows and the acceleration bound. Its optimum u* is unique
(the objective is strictly convex) and is one of a few candidate points:

- If a single row is active at u*, u* is the projection of u_nom onto that row's line.
- Otherwise u* is the intersection of two active rows with independent normals.

And at least one row active at u* is violated by u_nom: were every active row satisfied
by u_nom, u* would be the optimum of the problem with those rows alone (the KKT
conditions involve only them), whose optimum is u_nom itself, not u*. (Active rows with
parallel normals all coincide as lines with the violated one there; u* is then its
projection.) So the candidates are the projections onto the rows u_nom violates and
the intersections of those rows with every other row; ``V + V C`` points for V violated
rows among C, and u_nom itself (the optimum where it violates nothing).

A candidate is *certified* when it satisfies every row (to :data:`FEASIBLE`) and the
KKT conditions with its one or two rows: ``u_nom - u = sum lambda_r g_r`` with every
``lambda_r >= -FEASIBLE``. Feasibility and KKT make a point the global optimum of a
convex QP, so a certified candidate *is* u* (to the tolerance), whatever the rounding
of the enumeration; a QP with no certified candidate (infeasible, or too degenerate to
certify) is left to the caller's general solver. Vectorised over K independent QPs.
"""

from __future__ import annotations

import numpy as np

FEASIBLE = 1e-9
"""m/s^2: the slack of the feasibility and KKT tests of a candidate."""
PARALLEL = 1e-12
"""Rows whose unit normals' cross product is smaller than this are not intersected."""


def planar_qp(G: np.ndarray, h: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray,
                                                                         np.ndarray]:
    """The optima of K planar QPs and which of them are certified.

    Parameters
    ----------
    G : (K, C, 2) row normals (unit vectors; all-zero rows are ignored).
    h : (K, C) right-hand sides (finite).
    nominal : (K, 2) the points to project.

    Returns
    -------
    u : (K, 2) the certified optimum, or ``nominal`` where ``solved`` is False.
    solved : (K,) whether ``u`` is certified (module doc).
    """
    K, C, _ = G.shape
    gx, gy = G[..., 0], G[..., 1]
    used = (gx != 0.0) | (gy != 0.0)
    excess = gx * nominal[:, 0, None] + gy * nominal[:, 1, None] - h
    violated = used & (excess > 0.0)
    V = int(violated.sum(axis=1).max(initial=0))
    if V == 0:
        return nominal.copy(), np.ones(K, dtype=bool)
    # the violated rows first (an agent with fewer pads with other rows: more
    # candidates, never fewer)
    first = np.argsort(~violated, axis=1, kind="stable")[:, :V]
    agent = np.arange(K)[:, None]
    a = G[agent, first]  # (K, V, 2)
    h_a, excess_a, usable_a = h[agent, first], excess[agent, first], used[agent, first]
    # projections onto the rows a: u_nom - excess g (unit normals), lambda = excess
    projected = nominal[:, None, :] - excess_a[..., None] * a
    projected_ok = usable_a & (excess_a >= -FEASIBLE)
    # intersections of each row a with every row b: [a; b] u = [h_a; h_b]
    ax, ay = a[..., 0][..., None], a[..., 1][..., None]  # (K, V, 1)
    bx, by = gx[:, None, :], gy[:, None, :]  # (K, 1, C)
    hb = h[:, None, :]
    det = ax * by - ay * bx  # (K, V, C)
    independent = usable_a[..., None] & used[:, None, :] & (np.abs(det) > PARALLEL)
    safe = np.where(independent, det, 1.0)
    vx = (h_a[..., None] * by - hb * ay) / safe
    vy = (ax * hb - bx * h_a[..., None]) / safe
    # KKT: u_nom - v = lambda_a a + lambda_b b
    rx, ry = nominal[:, 0, None, None] - vx, nominal[:, 1, None, None] - vy
    lambda_a = (rx * by - ry * bx) / safe
    lambda_b = (ax * ry - ay * rx) / safe
    vertex_ok = independent & (lambda_a >= -FEASIBLE) & (lambda_b >= -FEASIBLE)
    # the candidates (K, 1 + V + V C) per component
    cx = np.concatenate([nominal[:, :1], projected[..., 0], vx.reshape(K, V * C)], axis=1)
    cy = np.concatenate([nominal[:, 1:], projected[..., 1], vy.reshape(K, V * C)], axis=1)
    ok = np.concatenate([np.ones((K, 1), dtype=bool), projected_ok,
                         vertex_ok.reshape(K, V * C)], axis=1)
    # feasibility of the candidates that passed KKT (most vertices do not), (n, C)
    k, j = np.nonzero(ok)
    rows = gx[k] * cx[k, j, None]
    rows += gy[k] * cy[k, j, None]
    rows -= h[k]
    ok[k, j] = rows.max(axis=1, initial=-np.inf) <= FEASIBLE
    ex, ey = cx - nominal[:, 0, None], cy - nominal[:, 1, None]
    distance = np.where(ok, ex * ex + ey * ey, np.inf)
    best = np.argmin(distance, axis=1)
    agent = np.arange(K)
    solved = np.isfinite(distance[agent, best])
    chosen = np.empty((K, 2))
    chosen[:, 0] = cx[agent, best]
    chosen[:, 1] = cy[agent, best]
    u = np.where(solved[:, None], chosen, nominal)
    return u, solved
