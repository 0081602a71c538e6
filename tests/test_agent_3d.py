"""The agent of a 3-D flock on a fake link: the vertical command goes out in NED (z down)
in both setpoint forms, and each vehicle climbs to its own take-off altitude."""

from __future__ import annotations

import time

import numpy as np
import pytest
from fake_bus import FakeBus
from fake_link import FakeLink

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.config import load_config
from swarm_bridge.link import modes
from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags

ALT = 12.0


def flocking_agent(flavour: str, dim: int,
                   flying_at: float = ALT) -> tuple[Agent, FakeLink, FakeBus, float]:
    """An agent FLOCKING over a vehicle already flying at ENU (0, 0, ``flying_at``), its
    take-off altitude ALT."""
    config = load_config(None, {"swarm.dim": dim, "swarm.altitude": ALT,
                                "agent.command_timeout": 0.05, "agent.command_retries": 0})
    link, bus = FakeLink(flavour, sysid=5), FakeBus()
    link.params["GUID_OPTIONS"] = 48.0
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.fly(agent.frame, (0.0, 0.0, flying_at), modes.control_mode_name(flavour))
    t = time.time()
    for _ in range(200):
        if agent.phase is AgentPhase.READY:
            break
        t += agent.period
        agent.step(t)
    assert agent.phase is AgentPhase.READY, agent.status()
    bus.send("start")
    t += agent.period
    agent.step(t)
    assert agent.phase is AgentPhase.FLOCKING
    return agent, link, bus, t


def test_ready_holds_at_the_take_off_altitude_not_at_the_overshoot() -> None:
    agent, _, _, _ = flocking_agent(modes.PX4, dim=3, flying_at=ALT + 3.0)
    try:
        assert agent.controller.hold_law is not None
        np.testing.assert_allclose(agent.controller.hold_law.goal[:3], [0.0, 0.0, ALT],
                                   atol=1e-6)
    finally:
        agent.shutdown()


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_a_neighbour_above_pulls_up_sent_as_negative_ned_z(flavour: str) -> None:
    agent, link, bus, t = flocking_agent(flavour, dim=3)
    try:
        link.set_fix(agent.frame, (0.0, 0.0, ALT), (0.0, 0.0, 0.0), at=t)
        record = StateRecord(7, 1, t, (0.0, 0.0, ALT + 20.0), (0.0, 0.0, 0.0),
                             StatusFlags.AIRBORNE, Flavour.PX4, "OFFBOARD")
        bus.records[7] = Received(record, t)
        first = len(link.setpoints)
        agent.step(t + agent.period)
        sent = link.setpoints[first:]
        assert len(sent) == 1
        north, east, down = sent[0]
        # the paper's average pulls toward x_j - d n, 8 m above: up in ENU, z < 0 in NED
        assert down < -0.5 and abs(north) < 1e-9 and abs(east) < 1e-9
        if flavour == modes.PX4:
            _, velocity_ned, accel_ned = link.global_targets[-1]
            np.testing.assert_allclose(accel_ned, sent[0])
            assert velocity_ned[2] <= 0.0  # the reference climbs (or starts at rest)
    finally:
        agent.shutdown()


def test_a_planar_agent_holds_its_altitude_whatever_is_above() -> None:
    agent, link, bus, t = flocking_agent(modes.ARDUPILOT, dim=2)
    try:
        link.set_fix(agent.frame, (0.0, 0.0, ALT), (0.0, 0.0, 0.0), at=t)
        record = StateRecord(7, 1, t, (0.0, 0.0, ALT + 20.0), (0.0, 0.0, 0.0),
                             StatusFlags.AIRBORNE, Flavour.PX4, "OFFBOARD")
        bus.records[7] = Received(record, t)
        first = len(link.setpoints)
        agent.step(t + agent.period)
        assert abs(link.setpoints[first][2]) < 1e-9
    finally:
        agent.shutdown()


def test_each_vehicle_climbs_to_its_own_altitude_and_goto_keeps_the_flocks() -> None:
    config = load_config(None, {"swarm.dim": 3, "swarm.altitude": ALT, "agent.altitude": 25.0})
    agent = Agent(config, FakeLink(modes.PX4, sysid=5), FakeBus())  # type: ignore[arg-type]
    try:
        assert agent.altitude == 25.0
        controller = agent.controller
        controller.hold_at(np.array([3.0, 4.0, 1.0]), climb=True)
        assert controller.hold_law is not None
        np.testing.assert_allclose(controller.hold_law.goal, [3.0, 4.0, 25.0, 0.0, 0.0, 0.0])
        controller.goto((40.0, 40.0))  # one destination altitude for the whole flock
        assert controller.law.goal is not None
        np.testing.assert_allclose(controller.law.goal[:3], [40.0, 40.0, ALT])
    finally:
        agent.shutdown()
