"""A vehicle that reboots mid-flight (``Fleet.reboot``: boot clock from zero, disarmed on
the ground, boot mode, streams reset), two agents flocking over Zenoh:

- ArduPilot, ``agent.on_reboot = "leave"``: the heartbeat shows the take-over signs first,
  the agent asks for SYSTEM_TIME, sees the boot clock restart, stops for good (phase
  REBOOTED) and leaves the swarm; its neighbour drops it at once and, alone, brakes to a
  hover; nothing reaches the rebooted vehicle any more.
- PX4, ``agent.on_reboot = "retake"``: the agent takes control again (OFFBOARD, arm, climb)
  and rejoins the flock.
"""

from __future__ import annotations

import time
from typing import Any

import pytest
from agent_support import agent_config, drive, fleet

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol

ALT = 5.0  # m: short climbs
REBOOTED = 2  # sysid of the vehicle that reboots


def setpoints(sim: Any, sysid: int) -> int:
    """Setpoints the vehicle received in either form."""
    by_type = sim.call(lambda: dict(sim.vehicle(sysid).stats.by_type))
    return sum(by_type.get(name, 0) for name in ("SET_POSITION_TARGET_LOCAL_NED",
                                                  "SET_POSITION_TARGET_GLOBAL_INT"))


@pytest.mark.parametrize(("flavour", "policy"), [("ardupilot", "leave"), ("px4", "retake")])
def test_a_vehicle_rebooting_mid_flight(flavour: str, policy: str) -> None:
    config = agent_config(**{"swarm.altitude": ALT, "swarm.n": 2, "agent.on_reboot": policy})
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, f"reboot-{flavour}")
    agents: list[Agent] = []
    try:
        with fleet(flavour, count=2, sysid_base=1,
                   positions={1: (0.0, 0.0, 0.0), 2: (12.0, 0.0, 0.0)}) as sim:
            agents = [Agent.connect(config, f"udpout:127.0.0.1:{sim.port(k)}", bus)
                      for k in range(2)]
            first, rebooted = agents
            drive(agents, lambda: all(a.phase is AgentPhase.READY for a in agents), 60.0,
                  "both agents airborne")
            bus.send_command("start", repeats=3)
            drive(agents, lambda: all(a.phase is AgentPhase.FLOCKING for a in agents), 10.0,
                  "both flocking")
            start = time.monotonic()
            drive(agents, lambda: time.monotonic() - start > 2.0, 10.0)
            sim.reboot(REBOOTED)
            at = time.monotonic()
            if policy == "leave":
                drive(agents, lambda: rebooted.phase is AgentPhase.REBOOTED
                      and REBOOTED not in bus.members() and first.controller.braking, 15.0,
                      "the rebooted agent stopped, gone from the swarm, its neighbour braking")
                noticed = time.monotonic() - at
                received = setpoints(sim, REBOOTED)
                time.sleep(0.2)  # datagrams in flight
                drive(agents, lambda: time.monotonic() - at > noticed + 2.0, 10.0)
                assert setpoints(sim, REBOOTED) == received
                assert rebooted.failure is not None and "rebooted" in rebooted.failure
                assert first.phase is AgentPhase.FLOCKING
                assert not sim.call(lambda: sim.vehicle(REBOOTED).armed)
                summary = f"stopped and left the swarm after {noticed:.2f} s"
            else:
                drive(agents, lambda: rebooted.phase is AgentPhase.CONFIGURING, 15.0,
                      "the agent taking control again")
                noticed = time.monotonic() - at
                drive(agents, lambda: rebooted.phase is AgentPhase.FLOCKING
                      and not first.controller.braking, 60.0, "the agent back in the flock")
                back = time.monotonic() - at
                vehicle = sim.vehicle(REBOOTED)
                assert sim.call(lambda: vehicle.armed and vehicle.mode_name == "OFFBOARD"
                                and vehicle.altitude > ALT - 1.0)
                summary = (f"taking control again after {noticed:.2f} s, back in the flock "
                           f"after {back:.2f} s")
            assert rebooted.link.reboots == 1
            assert first.link.reboots == 0
    finally:
        shutdown_agents(agents)
        bus.close()
        session.close()
    print(f"{flavour} vehicle {REBOOTED} rebooted mid-flight (agent.on_reboot = {policy}): "
          f"{summary}")
