"""The capacity figures of a SITL run from its workers' statistics, when one worker's
final statistics do not come back (killed before it wrote them)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from rich.console import Console

from swarm_bridge.config import load_config
from swarm_bridge.scenario import draw_initial
from swarm_bridge.sitl.recorder import Recording
from swarm_bridge.sitl.run import SitlRun
from swarm_bridge.sitl.worker import write_statistics

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "spaced.toml"


def _agent(sysid: int, ticks: int) -> dict[str, object]:
    return {"sysid": sysid, "phase": "FLOCKING", "ticks": ticks, "late_ticks": 1,
            "missed_ticks": 0, "setpoints": ticks, "brakes": {"late-tick": 1},
            "brake_setpoints": 2}


def test_a_worker_without_final_statistics_is_named_and_its_live_counters_stand_in(
        tmp_path: Path) -> None:
    config = load_config(CONFIG, {"swarm.n": 4})
    sysids, initial = draw_initial(config)
    output = io.StringIO()
    run = SitlRun(config, CONFIG, {}, sysids, initial, tmp_path / "run", seed=1,
                  console=Console(file=output, width=300), live=False)
    written, lost = tmp_path / "worker-0.json", tmp_path / "worker-1.json"
    write_statistics(written, {"worker": 0, "agents": [_agent(1, 100), _agent(2, 100)],
                               "lateness": [0.01, 0.02], "neighbour_ages": [0.05, 0.06]})
    assert not written.with_name("worker-0.json.partial").exists()
    run.stats_paths = [written, lost]
    run.live_counters = [{"worker": 1, "agents": [_agent(3, 90), _agent(4, 80)]},
                         {"worker": 1, "agents": [_agent(99, 5)]}]  # another machine's
    recording = Recording(np.zeros(1), np.zeros((1, 4, 6)), np.asarray(sysids), 0,
                          np.zeros((1, 4)), 0.0)
    capacity = run._capacity(recording, {})
    assert capacity["agents_reporting"] == 4 and capacity["ticks"] == 370
    assert capacity["workers_without_statistics"] == [1]
    assert capacity["brakes"] == {"late-tick": 4}
    assert "worker 1 left no statistics" in output.getvalue()
    run.live_counters = []
    assert run._capacity(recording, {})["agents_reporting"] == 2
    assert "its agents are not counted" in output.getvalue()
