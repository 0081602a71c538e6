"""``swarm-bridge sitl`` flies a 3-D flock (``configs/spaced-3d.toml``) with each flavour of
vehicle-sim: every vehicle takes off to its own initial altitude, the agents send the
vertical acceleration too (NED, z down), and the flock keeps its spacing and the altitude
bounds over real MAVLink and Zenoh."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from sitl_join_support import processes_mentioning, run_to_end

from swarm_bridge.report import read_trajectory_csv

pytestmark = pytest.mark.protocol

ROOT = Path(__file__).resolve().parent.parent
FLOOR, CEILING = 5.0, 40.0  # m: configs/spaced-3d.toml
DS = 6.0  # m: its safety distance
START_TOLERANCE = 3.0  # m, a vehicle's altitude at the start from its drawn one
# A stretched cell of the 3-D lattice (a regular tetrahedron with 14.1 m edges), two
# vehicles at 7 m and two at 17 m, at rest.
INITIAL = """sysid,x,y,z,vx,vy,vz
1,5.0,5.0,17.0,0,0,0
2,5.0,-5.0,7.0,0,0,0
3,-5.0,5.0,7.0,0,0,0
4,-5.0,-5.0,17.0,0,0,0
"""


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_both_flavours_fly_a_3d_flock_inside_the_altitude_bounds(tmp_path: Path,
                                                                 flavour: str) -> None:
    initial = tmp_path / "initial.csv"
    initial.write_text(INITIAL)
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm_bridge", "sitl",
            "--config", str(ROOT / "configs" / "spaced-3d.toml"), "--initial", str(initial),
            "--duration", "12", "--flavour", flavour, "--workers", "1", "--out", str(out),
            "--no-live"]
    returncode, stderr = run_to_end(argv, ROOT, timeout=300)
    assert returncode == 0, stderr[-4000:]
    assert processes_mentioning(str(out)) == []

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == 4 and metrics["components"] == 1
    assert metrics["min_separation"] >= DS
    assert FLOOR <= metrics["altitude_min"] < metrics["altitude_max"] <= CEILING
    _, sysids, states = read_trajectory_csv(out / "trajectory.csv")
    assert list(sysids) == [1, 2, 3, 4]
    drawn = np.loadtxt(initial, delimiter=",", skiprows=1)
    # the vehicles started in their two layers
    assert states[0, [0, 3], 2].min() > states[0, [1, 2], 2].max() + 5.0
    # and the flock stayed three-dimensional: two layers (8.5 m apart in the cell at d),
    # spacing kept
    assert np.ptp(states[-1, :, 2]) > 5.0
    assert 0.85 <= metrics["spacing_ratio"] <= 1.15, metrics
    # the flock moved vertically under the agents' own commands (not only horizontally)
    assert np.abs(states[:, :, 5]).max() > 0.05
    # each vehicle took off to its own initial altitude before the flock started (within
    # what the climb overshoots and the hold while the others climb lets it drift)
    start_error = float(np.abs(states[0, :, 2] - drawn[:, 3]).max())
    assert start_error <= START_TOLERANCE, states[0, :, 2]
