"""An agent started while its vehicle boots (a companion computer powered with the
autopilot): it waits for the autopilot to be ready, arms no sooner, and takes off.

The vehicle boots for a few seconds (SIM_BOOT_TIME), with the firmware's signals: no
position, SYS_STATUS pre-arm bit unhealthy, EKF in constant-position mode (ArduPilot),
arming refused with the firmware's result and text.
"""

from __future__ import annotations

import pytest
from agent_support import agent_config, drive, fleet

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol

ALT = 5.0  # m
BOOT = 3.0  # s: short for the suite, long enough that the agent meets the boot


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_agent_started_during_boot_waits_and_takes_off(flavour: str) -> None:
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, "boot")
    agent = None
    try:
        with fleet(flavour, sysid_base=4, boot_time=BOOT) as sim:
            agent = Agent.connect(agent_config(**{"swarm.altitude": ALT}),
                                  f"udpout:127.0.0.1:{sim.port(0)}", bus)
            booted_at_start = sim.call(lambda: sim.vehicle(4).boot_state.reason() is None)
            drive([agent], lambda: agent.phase is AgentPhase.READY, 90.0, "airborne")
            v = sim.vehicle(4)
            armed_at, boot_time = sim.call(lambda: (v.armed_at, v.params["SIM_BOOT_TIME"]))
            reasons = list(agent.link.statustext)
            print(f"{flavour}: armed {armed_at:.1f} s after start (boot {boot_time:g} s) "
                  f"after {agent.control.arm_attempts if agent.control else '?'} attempt(s); "
                  f"the vehicle said {reasons[-6:]}")
            assert not booted_at_start
            assert armed_at >= boot_time
            assert agent.position[2] == pytest.approx(ALT, abs=1.0)
    finally:
        if agent is not None:
            shutdown_agents([agent])
        bus.close()
        session.close()
