"""NeighbourTable: selection, ages and bounded extrapolation (pure logic)."""

from __future__ import annotations

import numpy as np
import pytest
from share_util import record

from swarm_bridge.share.bus import Received
from swarm_bridge.share.neighbours import NeighbourTable

NOW = 1.8e9


def _latest(*specs: tuple[int, float, tuple, tuple]) -> dict[int, Received]:
    return {
        sysid: Received(record(sysid=sysid, t=NOW - age, position=p, velocity=v), NOW)
        for sysid, age, p, v in specs
    }


def test_excludes_own_and_old_and_sorts():
    latest = _latest((5, 0.1, (1, 2, 3), (0, 0, 0)), (1, 0.0, (0, 0, 10), (0, 0, 0)),
                     (3, 2.5, (9, 9, 9), (0, 0, 0)), (2, 0.0, (4, 4, 4), (0, 0, 0)))
    nb = NeighbourTable(own_sysid=2, max_age=1.0, max_extrapolation=0.5).states(latest, NOW, 3)
    assert nb.sysids.tolist() == [1, 5]
    assert nb.states.shape == (2, 6)
    np.testing.assert_allclose(nb.ages, [0.0, 0.1], atol=1e-6)
    assert len(nb) == 2


def test_extrapolation_is_bounded():
    latest = _latest((1, 0.2, (0, 0, 10), (1, -2, 0.5)), (2, 0.9, (0, 0, 10), (1, -2, 0.5)))
    nb = NeighbourTable(own_sysid=9, max_age=1.0, max_extrapolation=0.5).states(latest, NOW, 3)
    np.testing.assert_allclose(nb.states[0], [0.2, -0.4, 10.1, 1, -2, 0.5], atol=1e-5)
    np.testing.assert_allclose(nb.states[1], [0.5, -1.0, 10.25, 1, -2, 0.5], atol=1e-5)
    np.testing.assert_allclose(nb.ages, [0.2, 0.9], atol=1e-5)


def test_future_record_is_not_extrapolated_backwards():
    latest = _latest((1, -0.3, (5, 5, 5), (10, 0, 0)))
    nb = NeighbourTable(2, 1.0, 0.5).states(latest, NOW, 2)
    np.testing.assert_allclose(nb.states[0], [5, 5, 10, 0])
    assert nb.ages[0] == pytest.approx(-0.3, abs=1e-5)


def test_planar_takes_x_y_vx_vy():
    latest = _latest((4, 0.0, (1, 2, 30), (3, 4, -5)))
    nb = NeighbourTable(1, 1.0, 0.0).states(latest, NOW, 2)
    assert nb.states.shape == (1, 4)
    np.testing.assert_allclose(nb.states[0], [1, 2, 3, 4])


def test_empty():
    for dim in (2, 3):
        nb = NeighbourTable(1, 1.0, 0.5).states({}, NOW, dim)
        assert nb.sysids.shape == (0,) and nb.ages.shape == (0,)
        assert nb.states.shape == (0, 2 * dim)


@pytest.mark.parametrize(("args", "dim"), [
    ((0, 1.0, 0.5), 2), ((1, 0.0, 0.5), 2), ((1, 1.0, -0.1), 2), ((1, float("inf"), 0.5), 2),
    ((1, 1.0, 0.5), 4),
])
def test_refuses_nonsense(args, dim):
    with pytest.raises(ValueError):
        NeighbourTable(*args).states({}, NOW, dim)
