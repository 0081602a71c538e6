"""Three agents fly their vehicles through lossy MAVLink links (``vehicle_sim.fault_proxy``:
30 % of the datagrams lost, 10 % duplicated, 10 % held back and overtaken, both
directions): they take control (the commands retried), take off, and the flock still
converges by the flock metrics (one component, speeds matched, spacing near d, no
collision), and stays so for 2 s. Duplicated and reordered position fixes are dropped as stale."""

from __future__ import annotations

import time

import numpy as np
import pytest
from agent_support import agent_config, close_proxied_flight, drive, fleet

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.metrics import (
    VELOCITY_TOLERANCE,
    component_count,
    flock_metrics,
    spacing_mean,
    velocity_mismatch,
)
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session
from vehicle_sim.fault_proxy import FaultProxy, Faults

pytestmark = pytest.mark.protocol

ALT = 5.0  # m: short climbs
LOSSY = Faults(loss=0.3, duplicate=0.1, reorder=0.1, hold=0.05)
STEADY_MISMATCH = VELOCITY_TOLERANCE  # m/s: the metrics' converged velocity mismatch
STEADY_TIME = 2.0  # s the flock stays converged (one component, spacing within 25 % of d)
MAX_FLOCK_TIME = 90.0  # s: the flock must converge within this (generous: a loaded machine)
PX4_PARAMS = {"COM_OF_LOSS_T": 5.0}
"""s: PX4's offboard-loss time as a lossy field link would set it (the default 1 s also
trips when this loaded test machine stalls the process for a second)."""


def test_a_flock_converges_through_30_percent_mavlink_loss_with_duplicates_and_reordering(
        ) -> None:
    config = agent_config(**{"swarm.altitude": ALT, "swarm.n": 3, "agent.command_retries": 8})
    starts = {1: (0.0, 0.0, 0.0), 2: (22.0, 0.0, 0.0)}
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, "lossy")
    agents: list[Agent] = []
    with fleet("ardupilot", count=2, sysid_base=1, positions=starts) as ap, \
            fleet("px4", sysid_base=3, positions={3: (8.0, 20.0, 0.0)},
                  params=PX4_PARAMS) as px4:
        ports = [("127.0.0.1", ap.port(0)), ("127.0.0.1", ap.port(1)),
                 ("127.0.0.1", px4.port(0))]
        proxies = [FaultProxy(port, LOSSY, seed=k).start() for k, port in enumerate(ports)]
        try:
            agents = [Agent.connect(config, p.connection, bus) for p in proxies]
            airborne = drive(agents, lambda: all(a.phase is AgentPhase.READY for a in agents),
                             90.0, "three agents airborne through lossy links")
            bus.send_command("start", repeats=3)
            times: list[float] = []
            states: list[list[np.ndarray]] = []
            steady: list[float] = []  # when the flock last became steady
            t0 = time.monotonic()

            def sample() -> bool:
                now = time.monotonic() - t0
                if times and now - times[-1] < 0.1:
                    return False
                times.append(now)
                states.append([np.concatenate([a.position[:2], a.velocity[:2]])
                               for a in agents])
                last = np.array(states[-1])
                ok = (component_count(last[:, :2], config.flock.c) == 1
                      and abs(spacing_mean(last[:, :2]) / config.flock.d - 1.0) < 0.25
                      and velocity_mismatch(last[:, 2:]) < STEADY_MISMATCH)
                if not ok:
                    steady.clear()
                elif not steady:
                    steady.append(now)
                return bool(steady) and now - steady[0] >= STEADY_TIME

            drive(agents, sample, MAX_FLOCK_TIME, "the flock converged through lossy links")
            assert all(a.phase is AgentPhase.FLOCKING for a in agents)
            metrics = flock_metrics(config.flock, 2, np.array(times), np.array(states), None)
            links = [a.link.stats for a in agents]
            print(f"30 % loss, 10 % duplicated, 10 % reordered: airborne after {airborne:.1f} s; "
                  f"converged and steady after {times[-1]:.1f} s of flocking: "
                  f"{metrics.to_json()}; proxies "
                  f"{[(p.stats.to_target, p.stats.to_client) for p in proxies]}; "
                  f"stale fixes dropped {[s.stale_fixes for s in links]}, commands sent "
                  f"{[s.commands_sent for s in links]}, timed out "
                  f"{[s.commands_timed_out for s in links]}")
        finally:
            close_proxied_flight(agents, proxies, bus, session)
    assert metrics.components == 1 and metrics.convergence_time is not None
    assert metrics.velocity_mismatch < STEADY_MISMATCH
    assert metrics.min_separation is not None and metrics.min_separation > 3.0
    assert metrics.spacing_ratio is not None and 0.75 < metrics.spacing_ratio < 1.25
    for proxy in proxies:
        for direction in (proxy.stats.to_target, proxy.stats.to_client):
            assert direction.dropped > 0.2 * direction.received  # the loss really happened
            assert direction.duplicated > 0 and direction.reordered > 0
    assert sum(s.stale_fixes for s in links) > 0  # duplicates and late fixes were dropped
    assert all(a.stats.setpoints_skipped == 0 for a in agents)
