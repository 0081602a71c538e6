"""``swarm-bridge sitl --join``: two parts of one swarm meet through one ``swarm-bridge router``
on loopback and fly as one flock after one ``swarm-bridge command start``."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
from share_util import free_port, swarm_bridge_cmd
from sitl_join_support import check_one_flock, fly_joined_swarm, make_parts, processes_mentioning

pytestmark = pytest.mark.protocol

DURATION = 30.0
"""s of flocking: enough for configs/aggregation.toml to join groups 45 m apart."""


def test_two_joined_parts_and_a_router_fly_as_one_flock(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    parts = make_parts(tmp_path)
    procs = []
    try:
        procs = fly_joined_swarm(
            parts, router=swarm_bridge_cmd("router", "--listen", endpoint),
            halves_connect=[endpoint, endpoint],
            command=swarm_bridge_cmd("command", "start", "--zenoh-connect", endpoint),
            duration=DURATION)
        procs[0].stop(signal.SIGINT)
        assert procs[0].proc.returncode == 0, procs[0].output
    finally:
        for proc in procs:
            proc.stop()
    check_one_flock(parts)
    for part in parts:
        assert processes_mentioning(str(part.out)) == []
