"""The SITL recorder: fixed-rate samples of the shared states, also when its thread is late."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
from share_util import record, wait_until

from swarm_bridge.report import read_trajectory_csv, write_trajectory_csv
from swarm_bridge.share.bus import Received
from swarm_bridge.share.neighbours import StateTable
from swarm_bridge.sitl.recorder import Recorder

RATE = 20.0
"""Hz, sim.sample_rate."""


class RestingBus:
    """Two members at rest, their states always fresh."""

    def latest(self) -> dict[int, Received]:
        now = time.time()
        return {s: Received(record(sysid=s, t=now, velocity=(0.0, 0.0, 0.0)), now)
                for s in (1, 2)}

    def table(self) -> StateTable:
        return StateTable.of(self.latest())


class OversleepingEvent(threading.Event):
    """Every fifth wait returns 0.3 s (6 periods) late, as a thread starved on a loaded
    machine does."""

    def __init__(self) -> None:
        super().__init__()
        self.waits = 0

    def wait(self, timeout: float | None = None) -> bool:
        self.waits += 1
        if self.waits % 5 == 0 and timeout is not None:
            timeout += 0.3
        return super().wait(timeout)


def test_a_late_recorder_never_writes_two_samples_at_one_time(tmp_path: Path) -> None:
    recorder = Recorder(RestingBus(), [1, 2], RATE)  # type: ignore[arg-type]
    stop = recorder._stop = OversleepingEvent()
    recorder.start()
    wait_until(lambda: stop.waits >= 20, 60.0, interval=0.05)
    recording = recorder.stop()
    assert recording.times.size >= 19
    assert np.all(np.diff(recording.times) >= 0.5 / RATE - 1e-3)
    path = tmp_path / "trajectory.csv"
    write_trajectory_csv(path, recording.times, recording.sysids, recording.states)
    times, sysids, states = read_trajectory_csv(path)  # one row per vehicle per sample
    assert list(sysids) == [1, 2] and times.size == recording.times.size
    np.testing.assert_allclose(states[:, 0, :3], np.tile([10.0, -20.0, 5.0], (times.size, 1)))
