"""``swarm-bridge bench flock`` end to end on a tiny matrix, and its pieces."""

from __future__ import annotations

import json
from pathlib import Path

from swarm_bridge.bench.flock import filter_cost, run_matrix, run_one, summarize
from swarm_bridge.cli import main

METRIC_KEYS = {"n", "seed", "strategy", "duration", "components", "min_separation",
               "spacing_mean", "spacing_ratio", "velocity_mismatch", "convergence_time",
               "navigation_error", "obstacle_clearance", "altitude_min", "altitude_max"}


def test_tiny_bench_writes_results_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    code = main(["bench", "flock", "--strategies", "spaced", "average", "--n", "3", "4",
                 "--seeds", "1", "--scenario", "both", "--filter", "both", "--duration", "2",
                 "--jobs", "1", "--out", str(out)])
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    rows = results["runs"]
    assert len(rows) == 2 * 2 * 2 * 2
    for row in rows:
        assert set(row) >= METRIC_KEYS
        assert {"scenario", "filter", "safety_distance", "wall_s"} <= set(row)
        assert (row["navigation_error"] is None) == (row["scenario"] == "aggregation")
        assert ("filter_stats" in row) == row["filter"]
    filtered = [r for r in rows if r["filter"]]
    assert all(r["filter_stats"]["agent_ticks"] == r["n"] * 40 for r in filtered)
    assert results["filter_cost"]["neighbours"] == 20
    summary = (out / "summary.md").read_text()
    assert "swarm-bridge bench flock --strategies spaced average --n 3 4" in summary
    for heading in ("## aggregation, filter on", "## aggregation, filter off",
                    "## navigation, filter on", "## navigation, filter off", "## Filter cost"):
        assert heading in summary
    assert summary.count("| spaced | 3 | 1 |") == 4 and summary.count("| average | 4 | 1 |") == 4


def test_matrix_runs_fewer_seeds_at_large_n() -> None:
    tasks = run_matrix(["spaced"], [10, 100], 3, ["aggregation"], [True, False], 5.0,
                       Path("configs"), large_seeds=1)
    assert [t["n"] for t in tasks].count(100) == 2 and [t["n"] for t in tasks].count(10) == 6
    assert tasks[0]["n"] == 100  # largest first


def test_run_one_reports_the_filter_cost(configs_dir: Path) -> None:
    row = run_one({"strategy": "spaced", "n": 5, "seed": 2, "scenario": "aggregation",
                   "filter": True, "duration": 1.0,
                   "config": str(configs_dir / "aggregation.toml")})
    assert row["n"] == 5 and row["seed"] == 2 and row["strategy"] == "spaced"
    assert row["filter_us_per_agent_tick"] > 0.0
    assert row["min_separation"] >= row["safety_distance"]


def test_filter_cost_micro_benchmark() -> None:
    cost = filter_cost(trials=20)
    assert cost["calls"] == 20 and cost["qp_calls"] > 0
    assert cost["qp_us_p50"] > 0.0


def test_obstacle_scenario_reports_the_clearance(configs_dir: Path) -> None:
    row = run_one({"strategy": "spaced", "n": 4, "seed": 1, "scenario": "obstacles",
                   "filter": True, "duration": 1.0,
                   "config": str(configs_dir / "obstacles.toml")})
    assert row["scenario"] == "obstacles" and row["navigation_error"] is not None
    assert row["obstacle_clearance"] > 0.0


def test_3d_scenario_reports_the_altitudes(configs_dir: Path) -> None:
    row = run_one({"strategy": "spaced", "n": 4, "seed": 1, "scenario": "3d",
                   "filter": True, "duration": 1.0,
                   "config": str(configs_dir / "spaced-3d.toml")})
    assert row["scenario"] == "3d" and row["navigation_error"] is None
    assert 5.0 <= row["altitude_min"] < row["altitude_max"] <= 40.0
    assert f"{row['altitude_min']:.1f} to {row['altitude_max']:.1f}" in summarize(
        [row], None, "bench")
