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
    """

    offset: np.ndarray
    distance: np.ndarray
    unit: np.ndarray


def neighbour_geometry(own: np.ndarray, others: np.ndarray, dim: int) -> Geometry:
    """Offsets, distances and unit vectors from each agent to each of its neighbour slots.

    Parameters
    ----------
    own : (M, 2 dim) agent states ``[p; v]`` (m, m/s).
    others : (M, Q, 2 dim) neighbour states; invalid slots may hold anything finite.
    dim : flock dimension f.
    """
    offset = others[..., :dim] - own[:, None, :dim]
    distance = np.sqrt(np.einsum("mqf,mqf->mq", offset, offset))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(distance[..., None] > 0.0, offset / distance[..., None], 0.0)
    return Geometry(offset, distance, unit)


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(N, N) Euclidean distances between the rows of ``positions`` (N, k), metres."""
    diff = positions[:, None, :] - positions[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def saturate(vectors: np.ndarray, limit: float) -> np.ndarray:
    """Scale each row of ``vectors`` (M, f) down to norm ``limit`` where it is larger."""
    if math.isinf(limit):
        return vectors
    norm = np.linalg.norm(vectors, axis=1)
    scale = np.where(norm > limit, limit / np.maximum(norm, 1e-300), 1.0)
    return vectors * scale[:, None]


def cosine_fade(x: np.ndarray | float) -> np.ndarray:
    """1 for x <= 0, ``(1 + cos(pi x)) / 2`` on (0, 1), 0 for x >= 1 (a smooth cut-off)."""
    x = np.asarray(x, dtype=float)
    return np.where(x <= 0.0, 1.0, np.where(x < 1.0, 0.5 * (1.0 + np.cos(np.pi * x)), 0.0))
