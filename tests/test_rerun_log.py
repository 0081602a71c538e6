"""``sim --rerun FILE.rrd``: the recording, read back with Rerun's own CLI (analytics off,
see :mod:`rerun_support`)."""

from __future__ import annotations

from pathlib import Path

import pytest
from rerun_support import FLOCK_ENTITIES, entity_rows, rerun_runner

from swarm_bridge.cli import main

pytestmark = pytest.mark.protocol


def test_sim_writes_a_recording_with_every_entity(tmp_path: Path, configs_dir: Path) -> None:
    recording = tmp_path / "run.rrd"
    assert main(["sim", "--config", str(configs_dir / "obstacles.toml"), "--n", "5",
                 "--duration", "3", "--out", str(tmp_path / "out"),
                 "--rerun", str(recording)]) == 0
    run = rerun_runner(tmp_path)
    rows = entity_rows(run, recording)
    samples = 3 * 20 + 1  # 3 s at sim.sample_rate = 20 Hz, both ends
    for entity in FLOCK_ENTITIES:
        assert rows[entity] == samples, entity
    assert rows["/world/obstacles"] == 1
    assert rows["/world/destination"] == 1
    agents = run("rrd", "print", "-vvv", "--entity", "/swarm/agents", str(recording))
    assert "Points3D:positions" in agents
