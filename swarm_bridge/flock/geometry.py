"""Relative geometry between agents and their neighbour slots (swarm ENU frame)."""

from __future__ import annotations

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
