"""``sim --rerun FILE.rrd``: the recording, read back with Rerun's own CLI.

Rerun's usage analytics are switched off first (``rerun analytics disable`` into a
private config directory), so nothing here reaches the network.
"""

from __future__ import annotations

import collections
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_bridge.cli import main

pytestmark = pytest.mark.protocol
CHUNK = re.compile(r"^Chunk\(\S+\) with (\d+) rows .* - (/\S+) - data columns")


@pytest.fixture
def rerun_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Run the ``rerun`` CLI of this environment with analytics disabled."""
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent))
    assert exe is not None, "rerun-sdk installs the rerun CLI"
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))

    def run(*args: str) -> str:
        done = subprocess.run([exe, *args], capture_output=True, text=True, timeout=120,
                              env=dict(os.environ))
        assert done.returncode == 0, done.stderr
        return done.stdout

    run("analytics", "disable")
    return run


def test_sim_writes_a_recording_with_every_entity(tmp_path: Path, configs_dir: Path,
                                                  rerun_cli) -> None:
    recording = tmp_path / "run.rrd"
    assert main(["sim", "--config", str(configs_dir / "obstacles.toml"), "--n", "5",
                 "--duration", "3", "--out", str(tmp_path / "out"),
                 "--rerun", str(recording)]) == 0
    rerun_cli("rrd", "verify", str(recording))
    rows: collections.Counter[str] = collections.Counter()
    for line in rerun_cli("rrd", "print", str(recording)).splitlines():
        match = CHUNK.match(line)
        if match:
            rows[match[2]] += int(match[1])
    samples = 3 * 20 + 1  # 3 s at sim.sample_rate = 20 Hz, both ends
    for entity in ("/swarm/agents", "/swarm/velocity", "/swarm/links",
                   "/metrics/components", "/metrics/min_separation", "/metrics/spacing",
                   "/metrics/velocity_mismatch"):
        assert rows[entity] == samples, entity
    assert rows["/world/obstacles"] == 1
    assert rows["/world/destination"] == 1
    agents = rerun_cli("rrd", "print", "-vvv", "--entity", "/swarm/agents", str(recording))
    assert "Points3D:positions" in agents
