"""The neighbour table: the bus's latest states turned into the control law's input.

Pure logic, no Zenoh, so it is unit-tested on its own. :class:`StateTable` holds the
latest states as arrays indexed by sysid (the bus updates one column per sample, so a read
costs no Python loop over the swarm); :class:`NeighbourTable` selects and extrapolates an
agent's neighbours from it in a few array operations. Frames: ENU metres and m/s in the
swarm frame; times in UNIX seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import msgspec
import numpy as np

if TYPE_CHECKING:
    from swarm_bridge.share.bus import Received
    from swarm_bridge.share.codec import CentroidRecord


SYSIDS = 256
"""Rows of a :class:`StateTable`: one per MAVLink sysid 0..255 (0 never holds a state)."""
_SYSID_BITS = 8
"""log2 of :data:`SYSIDS`."""
_SPATIAL = np.array([0, 1, 4, 2, 3, 5])
"""The rows of :attr:`StateTable.state` in a 3-D flock's order: x, y, z, vx, vy, vz."""
_NO_CENTROID = (0.0, 0.0, 0.0, -1.0)
_sum, _min_at = np.add.reduce, np.minimum.reduceat
"""A :attr:`StateTable.centroid` column without a record: no offset, degree -1."""


@dataclass(frozen=True)
class StateTable:
    """The latest state of each live member, by sysid column.

    Attributes
    ----------
    present: (256,) bool, the column holds a live member's state.
    time: (256,) float, s, UNIX epoch of each state's measurement; ``-inf`` where no state
        is held, so that an age alone tells an absent member (infinitely old).
    state: (6, 256) float, rows ``x, y, vx, vy, z, vz`` (ENU m, m/s, swarm frame): one
        block whose first four rows are a planar flock's ``[p; v]``, so that a selection
        takes a member's state in one contiguous copy.
    centroid: (4, 256) float, rows ``z_x, z_y, z_z, D``: the agreed-centroid record that
        came with each held state (:class:`~swarm_bridge.share.codec.CentroidRecord`, ENU m
        and the degree), ``D = -1`` where the state came without a valid one.
    """

    present: np.ndarray
    time: np.ndarray
    state: np.ndarray
    centroid: np.ndarray
    _cache: dict[str, float] = field(default_factory=dict, compare=False, repr=False)
    _rows: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict,
                                                            compare=False, repr=False)

    @classmethod
    def empty(cls) -> StateTable:
        """A table with no state (its arrays are written in place by :meth:`put`)."""
        return cls(np.zeros(SYSIDS, dtype=bool), np.full(SYSIDS, -np.inf),
                   np.zeros((6, SYSIDS)), _no_centroids())

    @classmethod
    def of(cls, latest: Mapping[int, Received]) -> StateTable:
        """The table of a sysid -> :class:`~swarm_bridge.share.bus.Received` mapping."""
        table = cls.empty()
        for sysid, got in latest.items():
            table.put(sysid, got.record.time, got.record.position, got.record.velocity,
                      got.centroid)
        return table

    def put(self, sysid: int, time: float, position: Sequence[float],
            velocity: Sequence[float], centroid: CentroidRecord | None = None) -> None:
        """Hold the state of ``sysid`` (UNIX s, ENU m, ENU m/s) and the centroid record
        that came with it (None: none)."""
        self._cache.clear()
        self._rows.clear()
        self.present[sysid] = True
        self.time[sysid] = time
        self.state[:, sysid] = (position[0], position[1], velocity[0], velocity[1],
                                position[2], velocity[2])
        if centroid is None:
            self.centroid[:, sysid] = _NO_CENTROID
        else:
            self.centroid[:, sysid] = (*centroid.offset, centroid.degree)

    def put_many(self, latest: Mapping[int, Received]) -> None:
        """:meth:`put` of every sysid -> :class:`~swarm_bridge.share.bus.Received` of
        ``latest``, in one write per array."""
        if not latest:
            return
        self._cache.clear()
        self._rows.clear()
        columns = np.fromiter(latest, dtype=np.intp, count=len(latest))
        got = list(latest.values())
        self.present[columns] = True
        self.time[columns] = [g.record.time for g in got]
        self.state[:, columns] = np.array(
            [(r.position[0], r.position[1], r.velocity[0], r.velocity[1], r.position[2],
              r.velocity[2]) for r in (g.record for g in got)], dtype=float).T
        self.centroid[:, columns] = np.array(
            [_NO_CENTROID if g.centroid is None else (*g.centroid.offset, g.centroid.degree)
             for g in got], dtype=float).T

    def block(self, dim: int) -> np.ndarray:
        """The states as (2 dim, 256) rows ``[p; v]`` of a ``dim``-D flock (a view of
        :attr:`state` for a planar flock, a copy in 3-D)."""
        return self.state[:4] if dim == 2 else self.state[_SPATIAL]

    def rows(self, dim: int) -> tuple[np.ndarray, np.ndarray]:
        """The states (256, 2 dim) ``[p; v]`` and centroid records (256, 4) by sysid row
        (row-major copies of :meth:`block` and :attr:`centroid`, made once until the next
        change: a batch's selection gathers whole rows of them)."""
        rows = self._rows.get(dim)
        if rows is None:
            rows = self._rows[dim] = (self.block(dim).T.copy(), self.centroid.T.copy())
        return rows

    def oldest(self) -> float:
        """UNIX time (s) of the oldest state held (``inf`` if none), computed once until
        the next :meth:`put` or :meth:`drop` (readers of one snapshot share it)."""
        oldest = self._cache.get("oldest")
        if oldest is None:
            oldest = self._cache["oldest"] = float(
                self.time.min(initial=np.inf, where=self.present))
        return oldest

    def drop(self, sysid: int) -> None:
        """Forget the state of ``sysid``."""
        self._cache.clear()
        self._rows.clear()
        self.present[sysid] = False
        self.time[sysid] = -np.inf
        self.centroid[:, sysid] = _NO_CENTROID

    def copy(self) -> StateTable:
        """A snapshot that later :meth:`put` calls on this table do not change."""
        return StateTable(self.present.copy(), self.time.copy(), self.state.copy(),
                          self.centroid.copy())


def _no_centroids() -> np.ndarray:
    return np.repeat(np.array(_NO_CENTROID)[:, None], SYSIDS, axis=1)


class Neighbours(msgspec.Struct, frozen=True):
    """The other members' states at one decision instant, sorted by sysid.

    Attributes
    ----------
    sysids: (q,) int array.
    states: (q, 2*dim) float array, ENU ``[p; v]`` (m, m/s), positions advanced to ``now``.
    ages: (q,) float array, s, ``now - record.time`` (not clipped; negative if the
        sender's clock runs ahead).
    offsets: (q, dim) float array, m ENU: the centroid offsets z_j of their records (0
        where none came).
    degrees: (q,) float array: their degrees D_j, -1 where no record came with the state.
    finite: every value of ``states`` is known to be finite (False: not checked, or not).
    youngest: s, the least of ``ages`` (None: not computed, or no neighbour).

    :func:`select_many` checks and computes the last two for all its agents at once
    (their reader would otherwise pay two array reductions per agent).
    """

    sysids: np.ndarray
    states: np.ndarray
    ages: np.ndarray
    offsets: np.ndarray
    degrees: np.ndarray
    finite: bool = False
    youngest: float | None = None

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
        return self.select(StateTable.of(latest), now, dim)

    def select(self, table: StateTable, now: float, dim: int) -> Neighbours:
        """:meth:`states` from a :class:`StateTable` (what an agent reads at its tick)."""
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        all_ages = now - table.time
        keep = ~(all_ages > self.max_age)  # an absent member's age is inf
        keep[self.own_sysid] = False
        rows = keep.nonzero()[0]
        ages = all_ages.take(rows)
        # whole rows of contiguous blocks, ufuncs not np.clip (whose Python wrapper costs
        # more than the work): half the time of fancy indexing (q, 2f) arrays
        block = table.block(dim).take(rows, axis=1)
        dt = np.minimum(np.maximum(ages, 0.0), self.max_extrapolation)
        block[:dim] += block[dim:] * dt
        centroid = table.centroid.take(rows, axis=1)
        return Neighbours(rows.astype(np.int64, copy=False), block.T.copy(), ages,
                          centroid[:dim].T, centroid[3])


def select_many(table: StateTable, selectors: Sequence[NeighbourTable], nows: Sequence[float],
                dim: int) -> list[Neighbours]:
    """:meth:`NeighbourTable.select` of several agents on one table, in one set of array
    operations: agent ``k`` selects with ``selectors[k]`` at its decision instant
    ``nows[k]`` (s, UNIX epoch), and gets the same neighbours, states, ages and records as
    its own select would give (the same operations on the same numbers, element by element;
    property-tested). A host stepping many agents together pays the array operations once
    instead of once per agent."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    m = len(selectors)
    if len(nows) != m:
        raise ValueError(f"{m} selectors and {len(nows)} decision instants")
    if not m:
        return []
    now = np.array(nows, dtype=float)
    own = np.array([s.own_sysid for s in selectors])
    max_age = np.array([s.max_age for s in selectors])
    limits = {s.max_extrapolation for s in selectors}
    all_ages = now[:, None] - table.time  # (M, 256)
    keep = ~(all_ages > max_age[:, None])  # an absent member's age is inf
    keep[np.arange(m), own] = False
    flat = np.flatnonzero(keep)  # row-major: each agent's sysids in ascending order
    rows = flat & (SYSIDS - 1)  # flat % SYSIDS (a power of two): a division costs more
    ages = all_ages[keep]
    by_row, centroids = table.rows(dim)
    states = by_row.take(rows, axis=0)  # whole rows: the (q, 2f) layout of a select
    extrapolation = (limits.pop() if len(limits) == 1 else  # one limit: a scalar
                     np.array([s.max_extrapolation for s in selectors]).take(flat >> _SYSID_BITS))
    dt = np.minimum(np.maximum(ages, 0.0), extrapolation)
    for axis in range(dim):  # one column at a time: a (q, f) block's rows are too short
        states[:, axis] += states[:, dim + axis] * dt
    centroid = centroids.take(rows, axis=0)
    offsets, degrees = centroid[:, :dim], centroid[:, 3]
    ends = np.searchsorted(flat, np.arange(1, m + 1) * SYSIDS).tolist()  # each agent's end
    sysids = rows.astype(np.int64, copy=False)
    with np.errstate(over="ignore", invalid="ignore"):  # inf - inf, or huge values: False
        finite = math.isfinite(_sum(states.ravel()))  # one sum: not finite if any term is not
    starts = [0, *ends[:-1]]
    seen = [start for start, end in zip(starts, ends, strict=True) if end > start]
    # each agent's youngest state: the runs between the agents with neighbours hold only
    # the previous one's (the empty ones are none), the last run ends with the array
    youngest = iter(_min_at(ages, seen).tolist() if seen else ())
    out = []
    for start, end in zip(starts, ends, strict=True):
        out.append(Neighbours(sysids[start:end], states[start:end], ages[start:end],
                              offsets[start:end], degrees[start:end], finite,
                              next(youngest) if end > start else None))
    return out
