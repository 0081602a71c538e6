"""``bench fleet``'s cost measurement flies its vehicles as an agent does."""

from __future__ import annotations

import pytest

from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.agent.take_control import STREAMS
from swarm_bridge.bench.vehicle_cost import bench_cost
from vehicle_sim.batch import MIN_VEHICLES


@pytest.mark.parametrize(("flavour", "mode"), [("ardupilot", "GUIDED"), ("px4", "OFFBOARD")])
def test_vehicles_fly_in_the_agents_mode_with_its_streams(flavour, mode):
    r = bench_cost(MIN_VEHICLES, flavour, 2.0, signed=flavour == "px4")
    assert r["modes"] == [mode] and r["armed"] == MIN_VEHICLES and r["lowest_m"] > 1.0
    agent = AgentConfig()
    asked = sum(agent.stream_rate if rate is None else rate for _, rate in STREAMS)
    assert r["tx_msgs_per_vehicle_s"] >= asked - 1.0
    assert r["rx_msgs_per_vehicle_s"] == pytest.approx(agent.rate + 1.0, abs=1.0)
    assert r["cpu_s"] > 0.0 and r["cpu_ms_per_vehicle_s"] > 0.0
    assert r["in_arrays"] > 0.5  # the steady flight of a fleet this size is stepped as arrays
