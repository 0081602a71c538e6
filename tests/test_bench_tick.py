"""``bench tick``: agents flown up on vehicle-sim, then stepped in lock step on played
telemetry, every agent ticking and sending a setpoint once per period."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_bridge.bench.tick import bench, requested_rates
from swarm_bridge.config import load_config

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "spaced.toml"


def test_the_rates_played_are_the_agents_requests() -> None:
    config = load_config(CONFIG, {"agent.stream_rate": 30.0})
    rates = requested_rates(config)
    assert rates[33] == 30.0  # GLOBAL_POSITION_INT at agent.stream_rate
    assert 30 not in rates and 32 not in rates  # ATTITUDE, LOCAL_POSITION_NED not asked for


@pytest.mark.protocol
def test_lock_step_ticks_every_agent_once_per_period() -> None:
    result = bench(CONFIG, n=2, periods=10, takeoff_timeout=120.0)
    assert result["flocking"] == 2
    assert result["ticks"] == 2 * 10
    assert result["setpoints"] == result["ticks"]
    assert result["cpu_s"] > 0.0
