"""Spatial cell keys: a state published under its cell, subscriptions to the cells in sight.

For swarms that outgrow one machine (issue 10): besides ``PREFIX/<swarm>/state/<sysid>``
(kept for membership views such as ``monitor`` and the SITL recorder), each member puts
its state on ``PREFIX/<swarm>/cell/<ix>/<iy>/<sysid>``, where ``(ix, iy)`` is a square
cell of side ``side >= reach`` in the swarm's ENU plane. A bus with cells subscribes to
``PREFIX/<swarm>/cell/<ix>/<iy>/*`` for each cell its hosted members can see instead of
``state/*``, so a worker receives the states of its own part of the swarm, not all of it.

Geometry (pure, no Zenoh: :class:`CellGrid`); positions in metres, swarm ENU; cells are
horizontal (a 3-D neighbour within ``reach`` is within ``reach`` horizontally too):

- cell ``(ix, iy)`` is the square ``[ix s, (ix+1) s) x [iy s, (iy+1) s)``;
- publishing, with hysteresis ``h``: a member keeps its published cell while its position
  is within ``h`` of that square in each axis (the square grown by ``h``), and takes the
  cell it is in once it is farther; so a vehicle on a border does not flip cells;
- so a member publishing in cell ``C`` is within ``sqrt(2) h`` of ``C``'s square, and a
  neighbour within ``reach`` of position ``p`` publishes in a cell whose square is within
  :attr:`CellGrid.need` ``= reach + sqrt(2) h`` of ``p``;
- subscribing, with the same margin: a member's cells are worked out again each time it
  has moved ``h / 2`` from where they last were (:meth:`CellGrid.watch`): every cell within
  ``need + 1.5 h``, plus the held cells still within ``need + 2.5 h`` (a member moving to
  and fro along a border does not re-declare). Between two updates the member is less
  than ``h / 2`` from the last one, so every cell within ``need + h`` of it is held: a
  cell is subscribed ``h`` of travel before any neighbour in it can be in sight (which
  covers the time Zenoh takes to route a new subscription), and no neighbour within
  ``reach`` is ever in an unsubscribed cell.

A worker subscribes to the union of its members' cells (:class:`CellSubscriptions`), one
ring-channel subscriber per cell, re-declared only when the union changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import zenoh

from swarm_bridge.share.keys import cell_key, cell_wildcard
from swarm_bridge.share.params import ShareConfig

Cell = tuple[int, int]
"""A cell index ``(ix, iy)``: east and north, in cell sides from the swarm origin."""


@dataclass(frozen=True)
class Watch:
    """A member's subscribed cells and where (ENU ``x``, ``y``, m) they were worked out."""

    x: float
    y: float
    cells: frozenset[Cell]


@dataclass(frozen=True)
class CellGrid:
    """The cell geometry of a swarm (see the module docstring).

    Attributes
    ----------
    side: m, the side of a cell; at least ``reach``.
    reach: m, the sight radius b (``flock.b``): neighbours farther away are never needed.
    hysteresis: m, ``h``: the publishing hysteresis and the subscription margin;
        ``0 <= h <= side / 2``.
    """

    side: float
    reach: float
    hysteresis: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.reach) and self.reach > 0.0):
            raise ValueError(f"reach must be a finite distance > 0 m, got {self.reach}")
        if not (math.isfinite(self.side) and self.side >= self.reach):
            raise ValueError(f"cell side must be finite and >= reach = {self.reach:g} m, "
                             f"got {self.side}")
        if not (math.isfinite(self.hysteresis) and 0.0 <= self.hysteresis <= self.side / 2):
            raise ValueError(f"hysteresis must be between 0 and side / 2 = {self.side / 2:g} m,"
                             f" got {self.hysteresis}")

    @property
    def need(self) -> float:
        """m: a neighbour within ``reach`` publishes in a cell within this of the viewer."""
        return self.reach + math.sqrt(2.0) * self.hysteresis

    def cell_of(self, x: float, y: float) -> Cell:
        """The cell containing ENU ``(x, y)`` m.

        Raises
        ------
        ValueError
            If a coordinate is not finite.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"no cell for a non-finite position ({x}, {y})")
        return math.floor(x / self.side), math.floor(y / self.side)

    def distance(self, x: float, y: float, cell: Cell) -> float:
        """m, Euclidean distance from ENU ``(x, y)`` to the square of ``cell`` (0 inside)."""
        x0, y0 = cell[0] * self.side, cell[1] * self.side
        dx = max(x0 - x, 0.0, x - (x0 + self.side))
        dy = max(y0 - y, 0.0, y - (y0 + self.side))
        return math.hypot(dx, dy)

    def published(self, x: float, y: float, current: Cell | None) -> Cell:
        """The cell to publish in at ENU ``(x, y)`` m, having published in ``current``
        (None: none yet): ``current`` while within ``hysteresis`` of its square in each
        axis, else the cell containing the position."""
        inside = self.cell_of(x, y)
        if current is None or current == inside:
            return inside
        x0, y0 = current[0] * self.side, current[1] * self.side
        h = self.hysteresis
        if x0 - h <= x <= x0 + self.side + h and y0 - h <= y <= y0 + self.side + h:
            return current
        return inside

    def cells_near(self, x: float, y: float, radius: float) -> frozenset[Cell]:
        """Every cell whose square is within ``radius`` m of ENU ``(x, y)`` m."""
        ix0, iy0 = self.cell_of(x - radius, y - radius)
        ix1, iy1 = self.cell_of(x + radius, y + radius)
        # one more on each side: a square exactly ``radius`` away (rounding included)
        return frozenset((ix, iy) for ix in range(ix0 - 1, ix1 + 2)
                         for iy in range(iy0 - 1, iy1 + 2)
                         if self.distance(x, y, (ix, iy)) <= radius)

    def subscribed(self, x: float, y: float, held: frozenset[Cell]) -> frozenset[Cell]:
        """The cells a member at ENU ``(x, y)`` m subscribes to, having held ``held``:
        every cell within ``need + 1.5 h``, plus the held ones still within ``need + 2.5 h``."""
        h = self.hysteresis
        add = self.cells_near(x, y, self.need + 1.5 * h)
        keep = frozenset(c for c in held if self.distance(x, y, c) <= self.need + 2.5 * h)
        return add | keep

    def watch(self, x: float, y: float, last: Watch | None) -> Watch:
        """A member at ENU ``(x, y)`` m: ``last`` while it is less than ``h / 2`` from where
        ``last`` was worked out, else :meth:`subscribed` anew (None: no cells held yet)."""
        if last is not None and math.hypot(x - last.x, y - last.y) < 0.5 * self.hysteresis:
            return last
        return Watch(x, y, self.subscribed(x, y, frozenset() if last is None else last.cells))


def cell_grid(share: ShareConfig, reach: float) -> CellGrid | None:
    """The grid of the ``[share]`` section for sight radius ``reach`` (m, ``flock.b``), or
    None when ``share.cells`` is off (the bus subscribes to every state)."""
    if not share.cells:
        return None
    return CellGrid(side=share.cell_side or reach, reach=reach, hysteresis=share.hysteresis)


class CellPublisher:
    """One member's publisher on its cell key, moved (with hysteresis) as it flies.

    Parameters
    ----------
    session:
        The bus's Zenoh session.
    prefix, swarm, sysid:
        The key's parts: ``PREFIX/<swarm>/cell/<ix>/<iy>/<sysid>``.
    grid:
        The swarm's :class:`CellGrid`.
    """

    def __init__(self, session: zenoh.Session, prefix: str, swarm: str, sysid: int,
                 grid: CellGrid) -> None:
        self._session = session
        self._prefix = prefix
        self._swarm = swarm
        self._sysid = sysid
        self.grid = grid
        self.cell: Cell | None = None
        self._publisher: zenoh.Publisher | None = None

    def put(self, payload: bytes, x: float, y: float, attachment: bytes | None = None) -> None:
        """Publish ``payload`` (an encoded state at ENU ``(x, y)`` m, with its
        ``attachment``) under the member's cell, re-declaring the publisher if the position
        moved it to another cell."""
        cell = self.grid.published(x, y, self.cell)
        if cell != self.cell or self._publisher is None:
            if self._publisher is not None:
                self._publisher.undeclare()
            self._publisher = self._session.declare_publisher(
                cell_key(self._prefix, self._swarm, cell, self._sysid))
            self.cell = cell
        self._publisher.put(payload, attachment=attachment)

    def undeclare(self) -> None:
        """Undeclare the publisher (no more states under a cell key)."""
        if self._publisher is not None:
            self._publisher.undeclare()
            self._publisher = None


class CellSubscriptions:
    """The state subscriptions of a bus with cells: one subscriber per cell of the union
    of its members' :meth:`CellGrid.watch` sets.

    :meth:`try_recv` has the interface of one ring-channel subscriber's, so the bus drains
    it as it drains ``state/*``. Not thread-safe: the bus calls :meth:`try_recv`,
    :meth:`move` and :meth:`forget` under its drain lock.

    Parameters
    ----------
    session:
        The bus's Zenoh session.
    prefix, swarm:
        The keys' parts.
    grid:
        The swarm's :class:`CellGrid`.
    ring:
        Samples each cell's ring channel keeps until the next drain.
    """

    def __init__(self, session: zenoh.Session, prefix: str, swarm: str, grid: CellGrid,
                 ring: int) -> None:
        self._session = session
        self._prefix = prefix
        self._swarm = swarm
        self.grid = grid
        self._ring = ring
        self._held: dict[int, Watch] = {}
        self._subscribers: dict[Cell, zenoh.Subscriber] = {}
        self._order: list[zenoh.Subscriber] = []
        self._next = 0
        self.redeclarations = 0

    @property
    def cells(self) -> frozenset[Cell]:
        """The cells subscribed to now."""
        return frozenset(self._subscribers)

    def move(self, sysid: int, x: float, y: float) -> None:
        """Member ``sysid`` is at ENU ``(x, y)`` m: update its cells (:meth:`CellGrid.watch`),
        and the subscriptions if the union changed."""
        last = self._held.get(sysid)
        watch = self.grid.watch(x, y, last)
        if watch is not last:
            self._held[sysid] = watch
            if last is None or watch.cells != last.cells:
                self._update()

    def forget(self, sysid: int) -> None:
        """Member ``sysid`` left the bus: its cells are no longer needed for it."""
        if self._held.pop(sysid, None) is not None:
            self._update()

    def _update(self) -> None:
        wanted = frozenset().union(*(w.cells for w in self._held.values()))
        if wanted == self.cells:
            return
        for cell in self.cells - wanted:
            self._subscribers.pop(cell).undeclare()
        for cell in sorted(wanted - self.cells):
            self._subscribers[cell] = self._session.declare_subscriber(
                cell_wildcard(self._prefix, self._swarm, cell),
                zenoh.handlers.RingChannel(self._ring))
        self._order = list(self._subscribers.values())
        self._next = 0
        self.redeclarations += 1

    def try_recv(self) -> zenoh.Sample | None:
        """The next queued state sample of any cell, or None once every cell's queue is
        empty (a drain costs one call per sample plus one per cell)."""
        order = self._order
        while self._next < len(order):
            sample = order[self._next].try_recv()
            if sample is not None:
                return sample
            self._next += 1
        self._next = 0
        return None

    def undeclare(self) -> None:
        """Undeclare every cell subscriber."""
        for sub in self._subscribers.values():
            sub.undeclare()
        self._subscribers.clear()
        self._order = []
        self._held.clear()
