"""``swarm-bridge sitl --vehicles arducopter``: the one-command swarm on real firmware.

Three ArduCopter SITL processes (the ``shared/`` build or ``SWARM_BRIDGE_ARDUCOPTER``),
homed at the initial positions, flown by the workers' agents for a short flock; the
outputs are those of a vehicle-sim run, the tlogs recorded from each vehicle's observer
link. Skipped without the binary.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from sitl_join_support import processes_mentioning, run_to_end
from test_sitl import ARDUPILOT_SAFE, ROOT, last_modes, workers_said

from swarm_bridge.report import read_trajectory_csv
from swarm_bridge.sitl.firmware import ARDUCOPTER, missing_reason

pytestmark = [pytest.mark.firmware, pytest.mark.protocol]

INITIAL = """sysid,x,y,vx,vy
1,-15.0,0.0,0,0
2,0.0,8.0,0,0
3,15.0,0.0,0,0
"""
CONFIG = """[swarm]
n = 3
dim = 2
altitude = 10.0

[flock]
strategy = "average"
aggregation = true
d = 12.0
c = 30.0

[sim]
duration = 15.0

[sitl]
workers = 1
takeoff_timeout = 300.0
"""
ALT = 10.0  # m


def test_three_arducopter_vehicles_fly_the_one_command_swarm(tmp_path: Path) -> None:
    reason = missing_reason(ARDUCOPTER)
    if reason is not None:
        pytest.skip(reason)
    (tmp_path / "initial.csv").write_text(INITIAL)
    (tmp_path / "sitl.toml").write_text(CONFIG)
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm_bridge", "sitl", "--config",
            str(tmp_path / "sitl.toml"), "--initial", str(tmp_path / "initial.csv"),
            "--vehicles", "arducopter", "--out", str(out), "--no-live"]
    returncode, stderr = run_to_end(argv, ROOT, timeout=600)
    assert returncode == 0, stderr[-4000:]
    assert processes_mentioning(str(out)) == []

    times, sysids, states = read_trajectory_csv(out / "trajectory.csv")
    assert list(sysids) == [1, 2, 3]
    assert times[-1] >= 14.0
    assert np.all(np.abs(states[-1, :, 2] - ALT) < 1.5)
    # each vehicle started at its initial position (homes at the initial states)
    start = states[0, :, :2]
    np.testing.assert_allclose(start, [[-15.0, 0.0], [0.0, 8.0], [15.0, 0.0]], atol=3.0)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == 3
    capacity = json.loads((out / "sitl.json").read_text())
    assert capacity["agents_reporting"] == 3 and capacity["vehicle_cpu_per_vehicle"] > 0.0
    for name in ("initial.csv", "snapshots.png", "series.png"):
        assert (out / name).stat().st_size > 0, name
    workdirs = sorted((out / "firmware").glob("arducopter-*"))
    assert len(workdirs) == 3 and all((w / "console.log").is_file() for w in workdirs)
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert [t.name for t in tlogs] == ["vehicle_1.tlog", "vehicle_2.tlog", "vehicle_3.tlog"]
    for tlog in tlogs:
        _, mode = last_modes(tlog)
        assert mode in ARDUPILOT_SAFE, (mode, workers_said(out))
