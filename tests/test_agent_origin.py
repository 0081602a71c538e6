"""``vehicle-sim`` and ``swarm-bridge agent`` on their defaults agree on the swarm origin,
and a vehicle far from ``swarm.origin`` stops the agent at once with the distance."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from share_util import subprocess_env, swarm_bridge_cmd

from swarm_bridge.config import load_config
from vehicle_sim.cli import build_parser
from vehicle_sim.testing import SimProcess

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
PARIS = "48.8566,2.3522,35"


def test_vehicle_sim_home_and_swarm_origin_defaults_agree() -> None:
    home = build_parser().parse_args(["--count", "1", "--base-port", "14560"]).home
    assert (home.lat, home.lon, home.alt) == load_config(None).swarm.origin


@pytest.mark.protocol
@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_vehicle_far_from_the_origin_stops_the_agent_with_the_distance(
        flavour: str) -> None:
    with SimProcess(1, flavour, args=("--home", PARIS)) as vehicles:
        result = subprocess.run(
            swarm_bridge_cmd("agent", "--config", str(CONFIGS / "aggregation.toml"),
                             "--mavlink", vehicles[0].connection, "--status", "0"),
            env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stderr
    assert "km from swarm.origin" in result.stderr, result.stderr
    assert "agent.max_origin_distance = 10 km" in result.stderr
    assert "GLOBAL_POSITION_INT" not in result.stderr
