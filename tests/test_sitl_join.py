"""``swarm-bridge sitl --join``: two parts of one swarm meet through Zenoh routers on
loopback (one central router, or one router per "machine" linked to the other) and fly
as one flock after one ``swarm-bridge command start``."""

from __future__ import annotations

from pathlib import Path

import pytest
from share_util import free_port, swarm_bridge_cmd
from sitl_join_support import (
    Process,
    check_one_flock,
    fly_joined_swarm,
    make_parts,
    processes_mentioning,
    stop_routers,
)

pytestmark = pytest.mark.protocol

DURATION = 30.0
"""s of flocking: enough for configs/aggregation.toml to join groups 45 m apart."""


@pytest.mark.parametrize("routers", ["one central router", "a router per machine"])
def test_two_joined_parts_fly_as_one_flock(tmp_path: Path, routers: str) -> None:
    first = f"tcp/127.0.0.1:{free_port()}"
    router_argv = [swarm_bridge_cmd("router", "--listen", first)]
    joins = [first, first]
    if routers == "a router per machine":
        second = f"tcp/127.0.0.1:{free_port()}"
        router_argv.append(swarm_bridge_cmd("router", "--listen", second, "--connect", first))
        joins = [first, second]
    parts = make_parts(tmp_path)
    procs: list[Process] = []
    try:
        router_procs, _ = fly_joined_swarm(
            procs, parts, routers=router_argv, halves_connect=joins,
            command=swarm_bridge_cmd("command", "start", "--zenoh-connect", joins[-1]),
            duration=DURATION)
        stop_routers(router_procs)
    finally:
        for proc in procs:
            proc.stop()
    check_one_flock(parts)
    for part in parts:
        assert processes_mentioning(str(part.out)) == []
