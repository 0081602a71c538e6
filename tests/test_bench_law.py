"""``swarm-bridge bench law``: the synthetic batches and the report (never the timings)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from swarm_bridge.bench.law import draw_batch, lattice
from swarm_bridge.cli import main


def test_lattice_is_triangular_at_spacing_d_nearest_first() -> None:
    points = lattice(12.0, 80.0)
    distance = np.hypot(points[:, 0], points[:, 1])
    assert np.all(np.diff(distance) >= 0.0) and distance[0] == 0.0
    assert np.all(distance <= 80.0)
    gaps = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    np.testing.assert_allclose(gaps.min(axis=1), 12.0)
    assert 140 <= points.shape[0] <= 180  # pi 80^2 / (12^2 sqrt(3) / 2) = 161


def test_batch_holds_each_agents_nearest_neighbours() -> None:
    rng = np.random.default_rng(3)
    points = lattice(12.0, 40.0)
    own, others, valid = draw_batch(rng, points, 2, 4, 10, 1.0, 2.0)
    assert own.shape == (4, 4) and others.shape == (4, 10, 4) and valid.all()
    assert np.all(np.linalg.norm(own[:, 2:], axis=1) <= 2.0)
    for k in range(4):
        gaps = np.linalg.norm(others[k, :, :2] - own[k, :2], axis=1)
        assert np.all(gaps > 0.0) and np.all(gaps < 12.0 * 2.1)
    few = draw_batch(rng, points, 2, 2, points.shape[0] + 5, 1.0, 2.0)[2]
    assert few.sum(axis=1).tolist() == [points.shape[0] - 1] * 2


def test_bench_law_writes_one_row_per_shape(tmp_path: Path, configs_dir: Path) -> None:
    out = tmp_path / "law"
    code = main(["bench", "law", "--config", str(configs_dir / "spaced.toml"), "--m", "1", "3",
                 "--q", "5", "20", "--draws", "3", "--out", str(out)])
    assert code == 0
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [(r["m"], r["q"]) for r in rows] == [(1, 5), (1, 20), (3, 5), (3, 20)]
    for row in rows:
        assert row["neighbours_mean"] == row["q"]
        assert row["law_us"] > 0.0 and row["filter_us"] > 0.0
        assert 0.0 <= row["qp_share"] <= 1.0
