"""``bench share --groups``: two groups 1 km apart, each hosted by its own worker process; with
cells each worker receives only its own group's states, and no neighbour is missed."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_bridge.bench.share_groups import SPACING, compare, layout


def test_groups_are_lattices_a_group_spacing_apart() -> None:
    first, second = layout(0, 5, 1000.0), layout(1, 5, 1000.0)
    assert first.shape == (5, 2)
    np.testing.assert_allclose(second - first, [[1000.0, 0.0]] * 5)
    assert min(np.hypot(*(first[1:] - first[0]).T)) == SPACING


@pytest.mark.protocol
def test_cells_cut_each_workers_deliveries_to_its_own_group() -> None:
    without, with_cells = compare(groups=2, size=4, spacing=1000.0, rate=20.0, duration=1.5)
    assert not without["cells"] and with_cells["cells"]
    for result in (without, with_cells):
        assert result["neighbour_pairs"] == 2 * 4 * 3      # each group sees itself only
        assert result["missed_neighbours"] == 0
        assert result["monitor_deliveries_per_s"] > 0.0
    assert with_cells["cells_subscribed_max"] > 0 and without["cells_subscribed_max"] == 0
    assert with_cells["worker_deliveries_per_s_max"] < without["worker_deliveries_per_s_min"]
