"""One agent's Zenoh link lost mid-flight: three agents, Zenoh clients of one router; the
third reaches the router through a relay (``tcp_cut.CutRelay``) that goes silent (no FIN,
no RST: a radio out of range). Its neighbours leave it out of their flock law once its
last state is older than ``agent.neighbour_timeout`` and drop it from the swarm when the
Zenoh link lease expires; the lost agent sees no fresh neighbour state, brakes to a hover
and holds there. When the link comes back it reconnects and flocks again."""

from __future__ import annotations

import time

import numpy as np
import pytest
from agent_support import agent_config, drive, fleet
from tcp_cut import CutRelay

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session
from vehicle_sim.testing import free_tcp_port

pytestmark = pytest.mark.protocol

ALT = 5.0  # m: short climbs
LEASE = 2.0  # s: the Zenoh link lease of every session (zenoh.lease)
LOST = 3  # sysid of the agent whose link is cut


def neighbour_ids(agent: Agent) -> set[int]:
    """Sysids in the agent's last flock decision."""
    return set() if agent.neighbours is None else set(agent.neighbours.sysids.tolist())


def test_a_lost_zenoh_link_drops_the_agent_from_its_neighbours_and_it_holds() -> None:
    router_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(ZenohConfig(mode="router", listen=(router_ep,), lease=LEASE))
    host, port = router_ep.removeprefix("tcp/").split(":")
    relay = CutRelay((host, int(port)))
    endpoints = [router_ep, router_ep, relay.endpoint]
    sessions = [open_session(ZenohConfig(mode="client", connect=(ep,), lease=LEASE))
                for ep in endpoints]
    buses = [SwarmBus(s, "cut") for s in sessions]
    config = agent_config(**{"swarm.altitude": ALT, "swarm.n": 3})
    starts = {1: (0.0, 0.0, 0.0), 2: (12.0, 0.0, 0.0), 3: (6.0, 10.0, 0.0)}
    agents: list[Agent] = []
    lost_vehicle = None
    try:
        with fleet("ardupilot", count=3, sysid_base=1, positions=starts) as sim:
            agents = [Agent.connect(config, f"udpout:127.0.0.1:{sim.port(k)}", bus)
                      for k, bus in enumerate(buses)]
            lost = agents[LOST - 1]
            lost_vehicle = sim.vehicle(LOST)
            drive(agents, lambda: all(a.phase is AgentPhase.READY for a in agents), 60.0,
                  "three agents airborne")
            buses[0].send_command("start", repeats=3)
            drive(agents, lambda: all(a.phase is AgentPhase.FLOCKING and len(neighbour_ids(a))
                                      == 2 for a in agents), 10.0, "three agents flocking")
            cut = time.monotonic()
            relay.cut()
            seen: dict[str, float] = {}

            def note(what: str, happened: bool) -> bool:
                if happened:
                    seen.setdefault(what, time.monotonic() - cut)
                return what in seen

            def dropped_and_braking() -> bool:
                others = agents[:LOST - 1]
                return all([
                    note("out of the flock law", all(LOST not in neighbour_ids(a)
                                                     for a in others)),
                    note("out of the swarm (lease)", all(LOST not in b.members()
                                                         for b in buses[:LOST - 1])),
                    note("lost agent braking", lost.controller.braking)])

            drive(agents, dropped_and_braking, 20.0, "the lost agent dropped and braking")
            held = time.monotonic()
            drive(agents, lambda: time.monotonic() - held > 3.0, 10.0)
            speed = sim.call(lambda: float(np.hypot(*lost_vehicle.velocity_ned[:2])))
            assert lost.phase is AgentPhase.FLOCKING and lost.controller.braking
            assert "braking=stale-neighbours" in lost.status()
            assert speed < 0.5, f"the lost vehicle still moves at {speed:.2f} m/s"
            assert not any(a.controller.braking for a in agents[:LOST - 1])
            assert all(neighbour_ids(a) == {1, 2} - {a.sysid} for a in agents[:LOST - 1])
            relay.restore()
            drive(agents, lambda: not lost.controller.braking
                  and all(LOST in neighbour_ids(a) for a in agents[:LOST - 1]), 30.0,
                  "the lost agent back in the flock")
            back = time.monotonic() - cut
    finally:
        shutdown_agents(agents)
        for bus in buses:
            bus.close()
        for session in sessions:
            session.close()
        relay.close()
        router.close()
    print(f"Zenoh link of agent {LOST} cut at 0 s (lease {LEASE:g} s, neighbour_timeout "
          f"{config.agent.neighbour_timeout:g} s): "
          + ", ".join(f"{what} at {t:.2f} s" for what, t in seen.items())
          + f"; hovering at {speed:.2f} m/s 3 s later; link restored, back in the flock "
          f"{back:.2f} s after the cut")
