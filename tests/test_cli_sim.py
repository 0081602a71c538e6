"""``swarm-bridge sim`` end to end: every output file of DESIGN section 6."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from swarm_bridge.cli import main
from swarm_bridge.report import read_trajectory_csv
from swarm_bridge.scenario import read_initial_csv

METRIC_KEYS = {"n", "seed", "strategy", "duration", "components", "min_separation",
               "spacing_mean", "spacing_ratio", "velocity_mismatch", "convergence_time",
               "navigation_error", "obstacle_clearance", "altitude_min", "altitude_max"}


def test_sim_writes_every_file(tmp_path: Path, configs_dir: Path) -> None:
    out = tmp_path / "run"
    code = main(["sim", "--config", str(configs_dir / "navigation.toml"), "--n", "6",
                 "--seed", "4", "--duration", "8", "--out", str(out)])
    assert code == 0
    for name in ("initial.csv", "trajectory.csv", "metrics.json", "snapshots.png", "series.png"):
        assert (out / name).stat().st_size > 0, name
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == METRIC_KEYS
    assert metrics["n"] == 6 and metrics["seed"] == 4 and metrics["duration"] == 8.0
    assert metrics["navigation_error"] is not None
    times, sysids, states = read_trajectory_csv(out / "trajectory.csv")
    assert list(sysids) == [1, 2, 3, 4, 5, 6]
    assert np.all(np.diff(times) <= 0.1 + 1e-9)  # at least 10 Hz
    assert np.allclose(states[..., 2], 10.0)  # planar flock at the configured altitude
    _, initial = read_initial_csv(out / "initial.csv", 2)
    np.testing.assert_allclose(initial[:, :2], states[0, :, :2], atol=1e-3)


def test_sim_replays_an_initial_csv(tmp_path: Path, configs_dir: Path) -> None:
    first, second = tmp_path / "a", tmp_path / "b"
    config = str(configs_dir / "aggregation.toml")
    assert main(["sim", "--config", config, "--n", "5", "--duration", "3",
                 "--out", str(first)]) == 0
    assert main(["sim", "--config", config, "--initial", str(first / "initial.csv"),
                 "--duration", "3", "--out", str(second)]) == 0
    _, _, a = read_trajectory_csv(first / "trajectory.csv")
    _, _, b = read_trajectory_csv(second / "trajectory.csv")
    np.testing.assert_allclose(a, b, atol=2e-3)
    assert json.loads((second / "metrics.json").read_text())["seed"] is None


def test_sim_refuses_a_bad_config(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[flock]\nd = 50\n")
    assert main(["sim", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "flock.d: expected d < c" in capsys.readouterr().err


def test_sim_refuses_a_bad_initial_csv(tmp_path: Path, configs_dir: Path, capsys) -> None:
    bad = tmp_path / "init.csv"
    bad.write_text("sysid,x,y,vx,vy\n1,0,0,nan,0\n")
    code = main(["sim", "--config", str(configs_dir / "aggregation.toml"), "--initial",
                 str(bad), "--out", str(tmp_path / "o")])
    assert code == 2
    assert "non-finite" in capsys.readouterr().err
