"""``swarm-bridge sitl`` navigates a ``spaced`` flock by agreed centroid estimates: the
agents exchange their records over Zenoh as attachments of their states, and the flock
stops with its centroid on the destination (its own estimates with the goal tolerance
stop it metres short: ``swarm-bridge sim`` of the same draw, 3.8 m)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from sitl_join_support import processes_mentioning, run_to_end

pytestmark = pytest.mark.protocol

ROOT = Path(__file__).resolve().parent.parent
DS = 6.0  # m: configs/spaced.toml's safety distance
NAVIGATION_ERROR = 2.5  # m: sim gives 0.00 with agreed estimates, 3.8 with its own
DESTINATION = "destination = [40.0, 40.0]"


def test_agreed_estimates_bring_the_flock_onto_its_destination(tmp_path: Path) -> None:
    text = (ROOT / "configs" / "spaced.toml").read_text()
    strategy = 'strategy = "spaced"\n'
    assert strategy in text
    config = tmp_path / "spaced-navigation.toml"
    config.write_text(text.replace(strategy, f"{strategy}{DESTINATION}\n"))
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm_bridge", "sitl", "--config", str(config),
            "--n", "8", "--duration", "40", "--workers", "2", "--out", str(out), "--no-live"]
    returncode, stderr = run_to_end(argv, ROOT, timeout=600)
    assert returncode == 0, stderr[-4000:]
    assert processes_mentioning(str(out)) == []

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == 8 and metrics["components"] == 1
    assert metrics["min_separation"] >= DS
    assert metrics["navigation_error"] <= NAVIGATION_ERROR, metrics
    workers = [json.loads(path.read_text())
               for path in sorted((out / "workers").glob("worker-?.json"))]
    assert len(workers) == 2
    assert all(w["centroids_received"] > 0 and w["centroids_rejected"] == {} for w in workers)
    assert all(w["states_rejected"] == {} for w in workers)
