"""Cell geometry (swarm_bridge.share.cells): cell of a position, publishing hysteresis and the
subscribed cells, property-tested: no neighbour within the sight radius b of any of a
worker's agents is ever in a cell the worker does not subscribe to, whatever the positions
and however the vehicles cross borders."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.share.cells import CellGrid, Watch, cell_grid
from swarm_bridge.share.keys import cell_key, cell_wildcard, sysid_from_key
from swarm_bridge.share.params import ShareConfig

coord = st.floats(-3000.0, 3000.0, allow_nan=False)
point = st.tuples(coord, coord)
step = st.tuples(st.floats(-40.0, 40.0), st.floats(-40.0, 40.0))


@st.composite
def grids(draw: st.DrawFn) -> CellGrid:
    reach = draw(st.floats(5.0, 200.0))
    side = reach * draw(st.floats(1.0, 3.0))
    return CellGrid(side=side, reach=reach, hysteresis=draw(st.floats(0.0, side / 2)))


def walk(start: tuple[float, float], steps: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The positions of a vehicle starting at ``start`` and moving by each of ``steps``."""
    path = [start]
    for dx, dy in steps:
        path.append((path[-1][0] + dx, path[-1][1] + dy))
    return path


def test_cell_of_is_the_square_containing_the_position() -> None:
    grid = CellGrid(side=80.0, reach=80.0, hysteresis=10.0)
    assert grid.cell_of(0.0, 0.0) == (0, 0)
    assert grid.cell_of(79.9, 80.0) == (0, 1)
    assert grid.cell_of(-0.1, -160.0) == (-1, -2)
    assert grid.distance(40.0, 40.0, (0, 0)) == 0.0
    assert grid.distance(-30.0, -40.0, (0, 0)) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="non-finite"):
        grid.cell_of(math.nan, 0.0)


@pytest.mark.parametrize(("side", "hysteresis", "match"), [
    (50.0, 10.0, "side"), (80.0, 41.0, "hysteresis"), (80.0, -1.0, "hysteresis"),
    (math.inf, 0.0, "side"),
])
def test_bad_grids_are_refused(side: float, hysteresis: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CellGrid(side=side, reach=80.0, hysteresis=hysteresis)


def test_the_share_section_gives_a_grid_only_with_cells_on() -> None:
    assert cell_grid(ShareConfig(), 80.0) is None
    grid = cell_grid(ShareConfig(cells=True, hysteresis=5.0), 80.0)
    assert grid == CellGrid(side=80.0, reach=80.0, hysteresis=5.0)
    assert cell_grid(ShareConfig(cells=True, cell_side=200.0), 80.0).side == 200.0


def test_cell_keys() -> None:
    key = cell_key("swarm", "s1", (-3, 12), 42)
    assert key == "swarm/s1/cell/-3/12/42"
    assert sysid_from_key(key) == 42
    assert cell_wildcard("lab/swarm", "s1", (0, -1)) == "lab/swarm/s1/cell/0/-1/*"
    for bad in ((1.0, 2), (True, 0), (1,)):
        with pytest.raises(ValueError, match="two integers"):
            cell_wildcard("swarm", "s1", bad)  # type: ignore[arg-type]


@settings(deadline=None)  # a loaded machine: never a timing
@given(grids(), point, st.lists(step, max_size=30))
def test_a_published_cell_is_within_the_hysteresis_of_the_vehicle(grid, start, steps) -> None:
    cell = None
    for x, y in walk(start, steps):
        cell = grid.published(x, y, cell)
        assert grid.distance(x, y, cell) <= math.sqrt(2.0) * grid.hysteresis + 1e-9


@settings(deadline=None)  # a loaded machine: never a timing
@given(grids(), point, st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
                                 min_size=1, max_size=30))
def test_a_vehicle_dithering_on_a_border_keeps_its_cell(grid, corner, dither) -> None:
    """A vehicle moving within h of where it first published (here: a cell corner) never
    changes cell: hysteresis, not one flip per crossing."""
    x0 = math.floor(corner[0] / grid.side) * grid.side
    y0 = math.floor(corner[1] / grid.side) * grid.side
    first = grid.published(x0, y0, None)
    for fx, fy in dither:
        assert grid.published(x0 + fx * grid.hysteresis, y0 + fy * grid.hysteresis,
                              first) == first


@settings(max_examples=150, deadline=None)  # a loaded machine: never a timing
@given(grids(), point, st.lists(step, max_size=40))
def test_a_moving_member_always_holds_every_cell_a_margin_beyond_its_sight(grid, start,
                                                                          steps) -> None:
    """Whatever the path: after every update (most of which change nothing) the member
    holds every cell within need + h, so every cell is subscribed h of travel early."""
    watch = None
    for x, y in walk(start, steps):
        watch = grid.watch(x, y, watch)
        assert grid.cells_near(x, y, grid.need + grid.hysteresis) <= watch.cells


@settings(max_examples=150, deadline=None)  # a loaded machine: never a timing
@given(grids(), st.lists(st.tuples(point, st.lists(step, max_size=12)), min_size=1, max_size=4),
       point, st.lists(step, max_size=12), st.floats(0.0, 1.0), st.floats(0.0, 2 * math.pi))
def test_every_neighbour_in_sight_of_an_agent_is_in_a_subscribed_cell(
        grid, agents, start, steps, where, bearing) -> None:
    """Any number of agents of a worker moving anyhow (their union of cells, updated at each
    move), and a neighbour that walks anyhow and ends within b of the first agent: its
    published cell is subscribed after every one of the agents' updates."""
    held: dict[int, Watch] = {}
    paths = [walk(a_start, a_steps) for a_start, a_steps in agents]
    for k, path in enumerate(paths):
        for x, y in path:
            held[k] = grid.watch(x, y, held.get(k))
    subscribed = frozenset().union(*(w.cells for w in held.values()))
    ax, ay = paths[0][-1]
    r = where * grid.reach
    end = (ax + r * math.cos(bearing), ay + r * math.sin(bearing))
    cell = None
    for x, y in walk((end[0] - sum(s[0] for s in steps), end[1] - sum(s[1] for s in steps)),
                     steps):
        cell = grid.published(x, y, cell)
    assert cell in subscribed


@settings(max_examples=100, deadline=None)  # a loaded machine: never a timing
@given(grids(), point, st.floats(0.0, 2 * math.pi), st.floats(0.0, 1.0), st.floats(0.05, 1.0))
def test_a_pair_crossing_borders_together_never_loses_sight(grid, start, heading, gap,
                                                           speed) -> None:
    """Two vehicles flying side by side (less than b apart) across several cells, states
    published and subscriptions updated at every step: at every step each one's published
    cell is among the other's subscribed cells (no gap during a crossing)."""
    ux, uy = math.cos(heading), math.sin(heading)
    offset = (gap * grid.reach * -uy, gap * grid.reach * ux)  # abreast, gap x b apart
    cells: list = [None, None]
    held: list = [None, None]
    stride = speed * grid.hysteresis + 0.05 * grid.side
    for k in range(int(3 * grid.side / stride) + 2):
        a = (start[0] + k * stride * ux, start[1] + k * stride * uy)
        b = (a[0] + offset[0], a[1] + offset[1])
        for i, (x, y) in enumerate((a, b)):
            cells[i] = grid.published(x, y, cells[i])
            held[i] = grid.watch(x, y, held[i])
        assert math.dist(a, b) <= grid.reach * (1.0 + 1e-12)
        assert cells[1] in held[0].cells and cells[0] in held[1].cells


@settings(deadline=None)  # a loaded machine: never a timing
@given(grids(), point, st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)))
def test_subscriptions_settle_when_a_vehicle_goes_to_and_fro(grid, here, to) -> None:
    """An agent moving back and forth over less than h: its cells change at most while it
    visits both ends once, then never (no re-declaration per oscillation)."""
    there = (here[0] + to[0] * grid.hysteresis / math.sqrt(2.0),
             here[1] + to[1] * grid.hysteresis / math.sqrt(2.0))
    settled = grid.watch(*there, grid.watch(*here, None)).cells
    watch = None
    for _ in range(3):
        for x, y in (here, there):
            watch = grid.watch(x, y, watch or Watch(*there, settled))
            assert watch.cells == settled


@pytest.mark.parametrize(("overrides", "key", "expected"), [
    ({"share.cell_side": 50.0}, "share.cell_side", "a side >= flock.b = 80 m"),
    ({"share.hysteresis": 41.0}, "share.hysteresis", "half the cell side (40 m)"),
    ({"share.hysteresis": -1.0}, "share.hysteresis", ">= 0"),
    ({"share.cells": 1}, "share.cells", "true or false"),
])
def test_the_share_section_is_validated(overrides, key, expected) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, overrides)
    assert info.value.key == key
    assert expected in str(info.value)


def test_the_share_section_loads_from_toml(tmp_path) -> None:
    path = tmp_path / "cells.toml"
    path.write_text("[share]\ncells = true\ncell_side = 120\nhysteresis = 15\n")
    config = load_config(path)
    assert cell_grid(config.share, config.flock.b) == CellGrid(side=120.0, reach=80.0,
                                                               hysteresis=15.0)
