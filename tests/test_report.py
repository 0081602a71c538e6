"""Run outputs: ``trajectory.csv`` (DESIGN section 6)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.report import (
    TRAJECTORY_HEADER,
    write_trajectory_csv,
)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 30), st.integers(1, 200))
def test_trajectory_csv_has_the_bytes_of_savetxt(seed: int, samples: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    times = np.arange(samples) * 0.05
    sysids = rng.permutation(np.arange(1, 256))[:n]
    states6 = rng.normal(0.0, 10.0 ** rng.uniform(-5, 6), (samples, n, 6))
    if states6.size:
        states6.flat[rng.integers(states6.size)] = np.nan
    table = np.empty((samples * n, 8))
    table[:, 0], table[:, 1] = np.repeat(times, n), np.tile(sysids, samples)
    table[:, 2:] = states6.reshape(-1, 6)
    with tempfile.TemporaryDirectory() as tmp:
        path, expected = Path(tmp) / "trajectory.csv", Path(tmp) / "savetxt.csv"
        write_trajectory_csv(path, times, sysids, states6)
        np.savetxt(expected, table, delimiter=",", header=TRAJECTORY_HEADER, comments="",
                   fmt=["%.3f", "%d", "%.4f", "%.4f", "%.4f", "%.4f", "%.4f", "%.4f"])
        assert path.read_bytes() == expected.read_bytes()

