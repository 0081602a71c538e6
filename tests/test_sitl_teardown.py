"""``SitlRun``'s teardown: every child is stopped whatever the final ``hold`` does."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest
from rich.console import Console

from swarm_bridge.config import load_config
from swarm_bridge.scenario import draw_initial
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.sitl.processes import Child
from swarm_bridge.sitl.run import SitlRun

pytestmark = pytest.mark.protocol

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "aggregation.toml"
LINGER = "import time; print('vehicle-sim ready', flush=True); time.sleep(600)"


class CrashedPartError(RuntimeError):
    """Stands for a part of the run that failed mid-flight."""


def test_a_hold_that_raises_still_stops_every_child(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    config = load_config(CONFIG, {"swarm.n": 2})
    sysids, initial = draw_initial(config)
    output = io.StringIO()
    run = SitlRun(config, CONFIG, {}, sysids, initial, tmp_path / "run", seed=1,
                  console=Console(file=output, width=200), live=False)
    started: list[Child] = []

    def start_vehicles(self: SitlRun) -> None:
        child = Child("vehicle-sim (stand-in)", [sys.executable, "-c", LINGER])
        self.children.append(child)
        started.append(child)
        child.wait_for_line("vehicle-sim ready", 60.0)

    def fly(self: SitlRun, bus: SwarmBus, telemetry: object, rerun_log: object) -> None:
        bus.close()  # a broken session: the final hold raises "SwarmBus is closed"
        raise CrashedPartError("a worker died")

    monkeypatch.setattr(SitlRun, "_start_vehicles", start_vehicles)
    monkeypatch.setattr(SitlRun, "_start_workers", lambda self, router: None)
    monkeypatch.setattr(SitlRun, "_fly", fly)
    with pytest.raises(CrashedPartError, match="a worker died"):
        run.run()
    assert len(started) == 1
    assert not started[0].running()
    assert "could not send hold (RuntimeError: SwarmBus is closed)" in output.getvalue()
