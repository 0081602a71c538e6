"""Relative geometry between agents and their neighbour slots (swarm ENU frame), and the
small vector helpers the strategies share."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Geometry(NamedTuple):
    """Pairwise quantities of a batch; shapes (M, Q, f) and (M, Q).

    ``offset[m, q]`` is ``p_q - p_m`` in metres, ``distance`` its norm and ``unit`` the
    direction ``n_mq`` of eq. 11 (zero where two agents coincide, so that a coincident
    neighbour shifts nothing rather than producing NaN).

    ``offset`` and ``unit`` are views of component-major storage (f, M, Q): a sum over the
    slots (``einsum("mq,mqf->mf", ...)``) or one component ``unit[..., k]`` then runs over
    contiguous memory instead of rows of f = 2 or 3 numbers.
    """

    offset: np.ndarray
    distance: np.ndarray
    unit: np.ndarray


def relative(own: np.ndarray, others: np.ndarray, start: int, dim: int) -> np.ndarray:
    """``others[..., start:start + dim] - own[:, None, start:start + dim]``, shape (M, Q, dim).

    The result is a view of component-major storage (dim, M, Q): the difference is taken
    one component at a time over the rows of slots, never over rows of dim numbers
    (own (M, S), others (M, Q, S); e.g. start 0 for positions, f for velocities).
    """
    out = np.empty((dim, *others.shape[:2]))
    for k in range(dim):
        np.subtract(others[..., start + k], own[:, start + k, None], out=out[k])
    return out.transpose(1, 2, 0)


def neighbour_geometry(own: np.ndarray, others: np.ndarray, dim: int) -> Geometry:
    """Offsets, distances and unit vectors from each agent to each of its neighbour slots.

    Parameters
    ----------
    own : (M, 2 dim) agent states ``[p; v]`` (m, m/s).
    others : (M, Q, 2 dim) neighbour states; invalid slots may hold anything finite.
    dim : flock dimension f.
    """
    offset = relative(own, others, 0, dim)
    components = offset.transpose(2, 0, 1)  # the (f, M, Q) storage
    distance = np.sqrt(np.einsum("fmq,fmq->mq", components, components))
    if math.isfinite(np.add.reduce(distance, axis=None)):
        # a plain division by the distance, made infinite where it is 0 (x / inf is 0,
        # to the sign of a zero), costs half the masked one below
        unit = components / np.where(distance > 0.0, distance, np.inf)
    else:  # a non-finite state somewhere: masked, so that a NaN distance gives 0, not NaN
        unit = np.zeros_like(components)
        np.divide(components, distance, out=unit, where=distance > 0.0)
    return Geometry(offset, distance, unit.transpose(1, 2, 0))


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(..., N, N) Euclidean distances between the rows of ``positions`` (..., N, k), metres
    (leading axes: a batch of configurations, e.g. the samples of a trajectory)."""
    n = positions.shape[-2]
    square = np.zeros((*positions.shape[:-2], n, n))
    for k in range(positions.shape[-1]):  # one component at a time: (N, N) rows, not (N, N, k)
        diff = positions[..., :, None, k] - positions[..., None, :, k]
        square += diff * diff
    return np.sqrt(square)


def saturate(vectors: np.ndarray, limit: float) -> np.ndarray:
    """Scale each row of ``vectors`` (M, f) down to norm ``limit`` where it is larger."""
    if math.isinf(limit):
        return vectors
    norm = np.sqrt(np.add.reduce(vectors * vectors, axis=1))  # np.linalg.norm's own formula
    scale = np.where(norm > limit, limit / np.maximum(norm, 1e-300), 1.0)
    return vectors * scale[:, None]


def dead_zone(vectors: np.ndarray, width: float | np.ndarray) -> np.ndarray:
    """Each row of ``vectors`` (M, f) shortened by ``width`` (a scalar, or (M,) one per
    row; 0 where it is shorter): a tolerance that keeps the direction and is continuous
    in the vector."""
    norm = np.sqrt(np.einsum("mf,mf->m", vectors, vectors))
    return vectors * (np.maximum(norm - width, 0.0) / np.maximum(norm, 1e-300))[:, None]


def cosine_fade(x: np.ndarray | float) -> np.ndarray:
    """1 for x <= 0, ``(1 + cos(pi x)) / 2`` on (0, 1), 0 for x >= 1 and NaN (a smooth
    cut-off).

    x is clipped to [0, 1] (NaN to 1) and the formula evaluated everywhere, in place: at
    0 and 1 it is exactly 1 and 0 (``cos(pi)`` is -1.0 in double precision), and a few
    numpy calls cost less than selecting the ramp's elements.
    """
    out = np.array(x, dtype=float)
    np.fmin(out, 1.0, out=out)
    np.fmax(out, 0.0, out=out)
    np.multiply(out, np.pi, out=out)
    np.cos(out, out=out)
    out += 1.0
    out *= 0.5
    return out
