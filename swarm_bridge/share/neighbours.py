"""The neighbour table: the bus's latest states turned into the control law's input.

Pure logic, no Zenoh, so it is unit-tested on its own. Frames: ENU metres and m/s in the
swarm frame; times in UNIX seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from swarm_bridge.share.bus import Received


@dataclass(frozen=True)
class Neighbours:
    """The other members' states at one decision instant, sorted by sysid.

    Attributes
    ----------
    sysids: (q,) int array.
    states: (q, 2*dim) float array, ENU ``[p; v]`` (m, m/s), positions advanced to ``now``.
    ages: (q,) float array, s, ``now - record.time`` (not clipped; negative if the
        sender's clock runs ahead).
    """

    sysids: np.ndarray
    states: np.ndarray
    ages: np.ndarray

    def __len__(self) -> int:
        return int(self.sysids.shape[0])


class NeighbourTable:
    """Select and extrapolate neighbour states for one agent.

    Parameters
    ----------
    own_sysid:
        The agent's own sysid, always excluded.
    max_age:
        s; a state older than this (``now - record.time > max_age``) is left out.
    max_extrapolation:
        s; positions are advanced by ``v * clip(age, 0, max_extrapolation)``.
    """

    def __init__(self, own_sysid: int, max_age: float, max_extrapolation: float) -> None:
        if not 1 <= own_sysid <= 255:
            raise ValueError(f"own_sysid must be 1..255, got {own_sysid}")
        if not (math.isfinite(max_age) and max_age > 0.0):
            raise ValueError(f"max_age must be a finite time > 0 s, got {max_age}")
        if not (math.isfinite(max_extrapolation) and max_extrapolation >= 0.0):
            raise ValueError(f"max_extrapolation must be a finite time >= 0 s, "
                             f"got {max_extrapolation}")
        self.own_sysid = own_sysid
        self.max_age = float(max_age)
        self.max_extrapolation = float(max_extrapolation)

    def states(self, latest: Mapping[int, Received], now: float, dim: int) -> Neighbours:
        """The neighbours' ENU states at ``now`` (s, UNIX epoch) for a ``dim``-D flock.

        For ``dim == 2`` the columns are ``x, y, vx, vy``; for ``dim == 3``
        ``x, y, z, vx, vy, vz``.
        """
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        picked = []
        for sysid in sorted(latest):
            if sysid == self.own_sysid:
                continue
            record = latest[sysid].record
            age = now - record.time
            if age > self.max_age:
                continue
            picked.append((sysid, age, record.position, record.velocity))
        q = len(picked)
        sysids = np.fromiter((p[0] for p in picked), dtype=np.int64, count=q)
        ages = np.fromiter((p[1] for p in picked), dtype=float, count=q)
        if q == 0:
            return Neighbours(sysids, np.zeros((0, 2 * dim)), ages)
        pos = np.array([p[2][:dim] for p in picked], dtype=float)
        vel = np.array([p[3][:dim] for p in picked], dtype=float)
        dt = np.clip(ages, 0.0, self.max_extrapolation)
        pos = pos + vel * dt[:, None]
        return Neighbours(sysids, np.hstack([pos, vel]), ages)
