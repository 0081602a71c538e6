"""A starved process mid-flight: the agents brake through the autopilot instead of leaving
their vehicles on an old acceleration target.

- vehicle-sim's telemetry held back for 2 s (``FaultProxy.hold``: a vehicle-sim stalled
  while the agents' setpoints still reach it): an ArduPilot and a PX4 agent see no fresh
  own fix, brake with zero-velocity setpoints that their vehicles fly (they slow down to
  a hover, neither sinking nor drifting away), and flock again when fresh fixes return;
- an agent process stopped (SIGSTOP) for 2 s: no setpoint reaches its ArduPilot vehicle,
  which stops itself at GUID_TIMEOUT; on SIGCONT the agent sends one brake for the stall,
  not a burst of the ticks it missed, and flies on.
"""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from agent_support import ORIGIN, agent_config, close_proxied_flight, drive, fleet, wait_until
from pymavlink import mavutil
from share_util import subprocess_env, swarm_bridge_cmd

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.tick import BrakeCause
from swarm_bridge.link.session import VELOCITY_TYPE_MASK
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session
from vehicle_sim.fault_proxy import FaultProxy, Faults
from vehicle_sim.vehicle.state import ACCELERATION, POSITION_VELOCITY, VELOCITY

pytestmark = pytest.mark.protocol

ALT = 5.0  # m: short climbs
STALL = 2.0  # s the telemetry is held back / the agent is stopped
MAX_AGE = 0.5  # s: agent.max_age, an own fix older than this is stale
MAX_SINK = 1.0  # m a braking vehicle may lose
HOVER_SPEED = 0.5  # m/s: slower than this the vehicle hovers
PX4_PARAMS = {"COM_OF_LOSS_T": 5.0}
"""s: PX4's offboard-loss time; the default 1 s also trips when this loaded test machine
stalls the test process (the agents' host) for a second."""


def _state(sim: Any, sysid: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(NED position m, NED velocity m/s, target kind) of one simulated vehicle."""
    vehicle = sim.vehicle(sysid)
    return sim.call(lambda: (np.array(vehicle.pm.pos), np.array(vehicle.pm.vel),
                             vehicle.target.kind))


def test_held_telemetry_brakes_both_flavours_through_the_autopilot_then_the_flock_resumes(
        ) -> None:
    config = agent_config(**{"swarm.altitude": ALT, "swarm.n": 2, "agent.max_age": MAX_AGE})
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, f"starved-{os.getpid()}")
    agents: list[Agent] = []
    with fleet("ardupilot", sysid_base=1) as ap, \
            fleet("px4", sysid_base=2, positions={2: (12.0, 0.0, 0.0)},
                  params=PX4_PARAMS) as px4:
        sims = {1: ap, 2: px4}
        proxies = [FaultProxy(("127.0.0.1", sim.port(0)), Faults()).start()
                   for sim in sims.values()]
        try:
            agents = [Agent.connect(config, p.connection, bus) for p in proxies]
            drive(agents, lambda: all(a.phase is AgentPhase.READY for a in agents), 90.0,
                  "both agents airborne")
            bus.send_command("start", repeats=3)
            bus.send_command("goto", (60.0, 0.0), repeats=3)  # a flock on the move
            t0 = time.monotonic()
            drive(agents, lambda: time.monotonic() - t0 > 6.0
                  and all(a.phase is AgentPhase.FLOCKING for a in agents), 30.0, "flocking")
            before = {s: _state(sim, s) for s, sim in sims.items()}
            for proxy in proxies:
                proxy.hold("to_client", STALL)
            lowest = {s: -before[s][0][2] for s in sims}
            t0 = time.monotonic()

            def sample() -> bool:
                for s, sim in sims.items():
                    lowest[s] = min(lowest[s], -_state(sim, s)[0][2])
                return time.monotonic() - t0 > STALL - 0.2

            drive(agents, sample, 10.0, "the end of the held telemetry")
            end = {s: _state(sim, s) for s, sim in sims.items()}
            causes = [dict(a.stats.brake_causes) for a in agents]
            brakes = [a.stats.brake_setpoints for a in agents]
            drive(agents, lambda: all(a.phase is AgentPhase.FLOCKING and not a.controller.braking
                                      for a in agents)
                  and _state(ap, 1)[2] == ACCELERATION and _state(px4, 2)[2] == POSITION_VELOCITY,
                  30.0, "the flock flying its commands again")
            resumed = {s: _state(sim, s) for s, sim in sims.items()}
        finally:
            close_proxied_flight(agents, proxies, bus, session)
    speeds = {s: float(np.hypot(*before[s][1][:2])) for s in sims}
    print(f"speeds before {speeds}; at the end of the stall "
          f"{ {s: float(np.hypot(*end[s][1][:2])) for s in sims} }; lowest {lowest} m; "
          f"brakes {causes}, brake setpoints {brakes}")
    assert all(v > HOVER_SPEED for v in speeds.values())  # the brake had work to do
    for k, s in enumerate(sims):
        assert causes[k].get(BrakeCause.OWN_FIX.value, 0) >= 1 and brakes[k] >= 5
        position, velocity, kind = end[s]
        assert kind == VELOCITY  # the agent's brake, flown by the vehicle's velocity loop
        # slowing down to a hover, at the vehicle's own deceleration
        assert float(np.hypot(*velocity[:2])) < max(HOVER_SPEED, 0.5 * speeds[s])
        assert lowest[s] > -before[s][0][2] - MAX_SINK
        drift = float(np.hypot(*(position - before[s][0])[:2]))
        assert drift < speeds[s] * STALL + 2.0  # it slowed down: never farther than cruising
        assert -resumed[s][0][2] > ALT - MAX_SINK


def _write_config(path: Path) -> Path:
    path.write_text("\n".join([
        "[swarm]", f"origin = [{ORIGIN[0]}, {ORIGIN[1]}, {ORIGIN[2]}]", f"altitude = {ALT}",
        "n = 1", f'id = "stopped-{os.getpid()}"', "", "[agent]", "command_timeout = 0.5",
        'start = "immediately"']) + "\n")
    return path


def _agent_setpoints(tlog: Path, sysid: int) -> list[tuple[float, int]]:
    """(UNIX s, type_mask) of every setpoint vehicle ``sysid`` received, in order."""
    log = mavutil.mavlink_connection(str(tlog), robust_parsing=True)
    out = []
    while (msg := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        if msg.target_system == sysid:
            out.append((float(msg._timestamp), int(msg.type_mask)))
    log.close()
    return out


def test_a_stopped_agent_leaves_its_vehicle_to_guid_timeout_and_sends_no_burst_on_resume(
        tmp_path: Path) -> None:
    guid_timeout = 1.0  # s: stopped within the stall (default 3 s)
    cfg = _write_config(tmp_path / "agent.toml")
    with fleet("ardupilot", sysid_base=4, tlog_dir=tmp_path / "tlogs",
               params={"GUID_TIMEOUT": guid_timeout}) as sim:
        child = subprocess.Popen(
            swarm_bridge_cmd("agent", "--config", str(cfg), "--mavlink",
                             f"udpout:127.0.0.1:{sim.port(0)}", "--status", "0"),
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            vehicle = sim.vehicle(4)
            wait_until(lambda: sim.call(lambda: vehicle.armed and vehicle.altitude > ALT - 0.6
                                        and vehicle.target.kind == ACCELERATION), 60.0,
                       "flying under the agent's acceleration setpoints")
            time.sleep(1.0)
            child.send_signal(signal.SIGSTOP)
            stopped = time.time()
            received = sim.call(lambda: vehicle.stats.setpoints_accepted)
            time.sleep(STALL)
            kind, vel, alt, still = sim.call(lambda: (
                vehicle.target.kind, list(vehicle.pm.vel), vehicle.altitude,
                vehicle.stats.setpoints_accepted))
            child.send_signal(signal.SIGCONT)
            resumed = time.time()
            wait_until(lambda: sim.call(lambda: vehicle.target.kind == ACCELERATION
                                        and vehicle.stats.setpoints_accepted > still + 20),
                       20.0, "the agent flying its commands again")
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=20)
        finally:
            if child.poll() is None:
                child.kill()
                child.communicate(timeout=10)
    assert still - received <= 2  # datagrams in flight when it stopped; then nothing
    assert kind == VELOCITY  # GUID_TIMEOUT zeroed the target: the vehicle stops itself
    assert float(np.hypot(*vel[:2])) < HOVER_SPEED and alt > ALT - MAX_SINK
    setpoints = _agent_setpoints(tmp_path / "tlogs" / "vehicle_4.tlog", 4)
    after = [mask for t, mask in setpoints if t > resumed - 0.05]
    during = [t for t, _ in setpoints if stopped + 0.5 < t < resumed - 0.05]
    assert during == []
    # the first tick after the stall is more than agent.max_lateness late: one brake
    assert after[0] == VELOCITY_TYPE_MASK
    assert "s late (agent.max_lateness" in err
    summary = err[err.rindex("shut down in phase"):]
    stats = ast.literal_eval(summary[summary.index("{"):summary.index("}\n") + 1])
    # one setpoint per tick at most: the missed deadlines were not caught up in a burst
    assert stats["missed_ticks"] >= STALL * 20 * 0.8
    assert stats["setpoints_sent"] <= stats["ticks"]
    assert stats["brake_causes"].get(BrakeCause.LATE_TICK.value, 0) >= 1


def test_a_neighbour_unheard_for_longer_than_old_neighbour_age_brakes_those_near_it() -> None:
    config = agent_config(**{"swarm.altitude": ALT, "swarm.n": 3, "safety.enabled": True,
                             "agent.old_neighbour_age": 0.5})
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, f"old-neighbour-{os.getpid()}")
    agents: list[Agent] = []
    positions = {1: (0.0, 0.0, 0.0), 2: (12.0, 0.0, 0.0), 3: (6.0, 10.0, 0.0)}
    with fleet("ardupilot", count=3, positions=positions) as sim:
        proxies = [FaultProxy(("127.0.0.1", sim.port(k)), Faults()).start() for k in range(3)]
        try:
            agents = [Agent.connect(config, p.connection, bus) for p in proxies]
            drive(agents, lambda: all(a.phase is AgentPhase.READY for a in agents), 90.0,
                  "the three agents airborne")
            bus.send_command("start", repeats=3)
            t0 = time.monotonic()
            drive(agents, lambda: time.monotonic() - t0 > 3.0
                  and all(a.phase is AgentPhase.FLOCKING for a in agents), 30.0, "flocking")
            before = [dict(a.stats.brake_causes) for a in agents]
            # vehicle 1's telemetry held back: its agent publishes no state meanwhile
            proxies[0].hold("to_client", STALL)
            t0 = time.monotonic()
            drive(agents, lambda: time.monotonic() - t0 > STALL - 0.2, 10.0,
                  "the end of the held telemetry")
            during = [dict(a.stats.brake_causes) for a in agents]
            drive(agents, lambda: all(a.phase is AgentPhase.FLOCKING and not a.controller.braking
                                      for a in agents), 30.0, "the flock flying on")
        finally:
            close_proxied_flight(agents, proxies, bus, session)
    print(f"brakes before the stall {before}, after it {during}")
    old = BrakeCause.OLD_NEIGHBOUR.value
    assert all(b.get(old, 0) == 0 for b in before)
    assert during[0].get(BrakeCause.OWN_FIX.value, 0) >= 1  # the stalled one: its own fix
    # its neighbours, which still hear each other, brake for it instead of flying on
    assert all(d.get(old, 0) >= 1 for d in during[1:])
