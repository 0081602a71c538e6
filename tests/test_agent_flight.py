"""Agents flying simulated vehicles over real MAVLink/UDP and Zenoh on loopback.

- two agents (one ArduPilot, one PX4) converge toward the spacing d;
- an agent killed mid-flight (SIGKILL) drops out of its neighbour's table within 1 s;
- a GCS mode change makes the agent stop commanding at once;
- SIGINT to ``swarm-bridge agent`` leaves the vehicle hovering in hold (or landing).
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from agent_support import (
    ORIGIN,
    agent_config,
    drive,
    fleet,
    free_tcp_port,
    wait_until,
    zenoh_pair,
)
from pymavlink import mavutil
from share_util import subprocess_env, swarm_bridge_cmd

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import StatusFlags
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol

ALT = 5.0  # m, flight altitude of these tests (short climbs)


def _by_type(sim: Any, sysid: int, name: str) -> int:
    return int(sim.call(lambda: sim.vehicle(sysid).stats.by_type.get(name, 0)))


def _setpoints(sim: Any, sysid: int) -> int:
    """Setpoints the vehicle received in either form (ArduPilot LOCAL_NED, PX4 GLOBAL_INT)."""
    return sum(_by_type(sim, sysid, name) for name in ("SET_POSITION_TARGET_LOCAL_NED",
                                                        "SET_POSITION_TARGET_GLOBAL_INT"))


def _write_config(path: Path, **agent: Any) -> Path:
    lines = ["[swarm]", f"origin = [{ORIGIN[0]}, {ORIGIN[1]}, {ORIGIN[2]}]",
             f"altitude = {ALT}", "", "[agent]", "command_timeout = 0.5"]
    lines += [f"{k} = {v!r}".replace("'", '"') for k, v in agent.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _deadlines(agent: Agent) -> tuple[int, float]:
    """The tick deadlines the agent's clock has passed (ticked or missed), and its next one
    (UNIX time, s)."""
    stats = agent.stats
    return stats.ticks + stats.missed_ticks, agent.clock.next_deadline(time.time())


PX4_OFF = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "VFR_HUD",
           "POSITION_TARGET_LOCAL_NED")
"""Streams of PX4's onboard link the agent reads none of."""


def test_two_agents_converge_over_zenoh() -> None:
    listen, connect = zenoh_pair()
    config = agent_config(**{"swarm.altitude": ALT})
    with fleet("ardupilot", sysid_base=1, positions={1: (0.0, 0.0, 0.0)}) as ap, \
            fleet("px4", sysid_base=2, positions={2: (30.0, 0.0, 0.0)}) as px4:
        sa, sb = open_session(listen), open_session(connect)
        bus_a, bus_b = SwarmBus(sa, "pair"), SwarmBus(sb, "pair")
        agents: list[Agent] = []
        try:
            agents = [Agent.connect(config, f"udpout:127.0.0.1:{ap.port(0)}", bus_a),
                      Agent.connect(config, f"udpout:127.0.0.1:{px4.port(0)}", bus_b)]
            drive(agents, lambda: all(a.phase is AgentPhase.READY for a in agents), 60.0,
                  "both agents airborne")
            start = np.linalg.norm(agents[0].position[:2] - agents[1].position[:2])
            assert start == pytest.approx(30.0, abs=1.5)
            bus_a.send_command("start", repeats=3)
            drive(agents, lambda: all(a.phase is AgentPhase.FLOCKING for a in agents), 5.0,
                  "both flocking")
            counted = [_deadlines(a) for a in agents]
            unread = {kind: agents[1].link.stats.counts.get(kind, 0) for kind in PX4_OFF}
            t0 = time.monotonic()
            drive(agents, lambda: time.monotonic() - t0 > 15.0, 30.0)
            # PX4's onboard link streams these by default; the agent turned them off
            assert {kind: agents[1].link.stats.counts.get(kind, 0) for kind in PX4_OFF} \
                == unread
            gap = np.linalg.norm(agents[0].position[:2] - agents[1].position[:2])
            print(f"pair: {start:.2f} m apart at start, {gap:.2f} m after 15 s (d = 12 m); "
                  f"ages p50 {[a.stats.percentile('neighbour_ages', 50) for a in agents]} s")
            assert abs(gap - config.flock.d) < 3.0, f"distance {gap:.2f} m, d = 12 m"
            for agent in agents:
                assert abs(agent.position[2] - ALT) < 1.0
                assert agent.stats.setpoints_skipped == 0
                # flown on fresh neighbour states (their latency is measured by bench sitl)
                assert agent.stats.percentile("neighbour_ages", 50) \
                    < config.agent.neighbour_timeout
            for agent, (count, deadline) in zip(agents, counted, strict=True):
                now_count, now_deadline = _deadlines(agent)
                assert now_count - count == round((now_deadline - deadline) / agent.period)
            assert _by_type(ap, 1, "SET_POSITION_TARGET_LOCAL_NED") > 100
        finally:
            shutdown_agents(agents)
            bus_a.close()
            bus_b.close()
            sa.close()
            sb.close()


def test_killed_agent_drops_out_within_one_second(tmp_path: Path) -> None:
    port = free_tcp_port()
    cfg = _write_config(tmp_path / "agent.toml", start="command")
    with fleet("ardupilot", count=2, sysid_base=1,
               positions={1: (0.0, 0.0, 0.0), 2: (15.0, 0.0, 0.0)}) as sim:
        session = open_session(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)))
        bus = SwarmBus(session, "default")
        agent = Agent.connect(agent_config(**{"swarm.altitude": ALT}),
                      f"udpout:127.0.0.1:{sim.port(0)}", bus)
        child = subprocess.Popen(
            swarm_bridge_cmd("agent", "--config", str(cfg), "--mavlink",
                             f"udpout:127.0.0.1:{sim.port(1)}", "--zenoh-connect",
                             f"tcp/127.0.0.1:{port}", "--status", "0"),
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            def sees_airborne() -> bool:
                held = bus.latest().get(2)
                return held is not None and bool(held.record.flags & StatusFlags.AIRBORNE)

            drive([agent], lambda: agent.phase is AgentPhase.READY and sees_airborne(), 60.0,
                  "both airborne")
            child.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            drive([agent], lambda: 2 not in bus.latest(), 5.0, "neighbour 2 dropped")
            gone = time.monotonic() - killed
            print(f"killed neighbour dropped out after {gone * 1000:.0f} ms")
            assert gone < 1.0, f"killed neighbour still in the table after {gone:.2f} s"
            table = agent.neighbourhood.table.states(bus.latest(), time.time(), 2)
            assert 2 not in table.sysids.tolist()
        finally:
            if child.poll() is None:
                child.kill()
            child.wait(10)
            if child.stderr:
                child.stderr.close()
            agent.shutdown()
            bus.close()
            session.close()


@pytest.mark.parametrize("flavour,gcs_mode", [("ardupilot", "LOITER"), ("px4", "HOLD")])
def test_gcs_mode_change_stops_commanding(flavour: str, gcs_mode: str) -> None:
    session = open_session(ZenohConfig())
    bus = SwarmBus(session, "gcs")
    with fleet(flavour, sysid_base=5) as sim:
        agent = Agent.connect(agent_config(**{"swarm.altitude": ALT}),
                      f"udpout:127.0.0.1:{sim.port(0)}", bus)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sim.port(0)}",
                                         source_system=255, source_component=190)
        try:
            drive([agent], lambda: agent.phase is AgentPhase.READY, 60.0, "airborne")
            drive([agent], lambda: agent.stats.setpoints_sent > 10, 5.0)
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS: the vehicle learns the peer
            main, sub = {"LOITER": (5, 0), "HOLD": (4, 3)}[gcs_mode]
            gcs.mav.command_long_send(5, 1, 176, 0, 1, main, sub, 0, 0, 0, 0)
            took = drive([agent], lambda: agent.phase is AgentPhase.PILOT, 5.0, "pilot phase")
            print(f"{flavour}: GCS {gcs_mode} noticed after {took * 1000:.0f} ms")
            assert took < 2.5  # the next heartbeat (1 Hz) tells the agent
            sent = agent.link.stats.sent_setpoints
            time.sleep(0.2)  # datagrams already in flight
            at_vehicle = _setpoints(sim, 5)
            assert at_vehicle > 10
            t0 = time.monotonic()
            drive([agent], lambda: time.monotonic() - t0 > 1.5, 5.0)
            assert agent.link.stats.sent_setpoints == sent
            assert _setpoints(sim, 5) == at_vehicle
            assert agent.link.mode == gcs_mode and agent.link.armed
            assert agent.stats.published > 0
            record = bus.latest()[5].record
            assert record.flags & StatusFlags.PILOT_OVERRIDE
            assert not record.flags & StatusFlags.IN_CONTROL
        finally:
            gcs.close()
            agent.shutdown()
            bus.close()
            session.close()


@pytest.mark.parametrize("flavour,exit_action,modes", [
    ("ardupilot", "hold", ("BRAKE", "LOITER")),
    ("px4", "hold", ("AUTO_LOITER",)),
    ("ardupilot", "land", ("LAND",)),
])
def test_sigint_leaves_the_vehicle_safe(tmp_path: Path, flavour: str, exit_action: str,
                                        modes: tuple[str, ...]) -> None:
    cfg = _write_config(tmp_path / "agent.toml", exit_action=exit_action, start="immediately")
    with fleet(flavour, sysid_base=3) as sim:
        child = subprocess.Popen(
            swarm_bridge_cmd("agent", "--config", str(cfg), "--mavlink",
                             f"udpout:127.0.0.1:{sim.port(0)}", "--status", "1"),
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            vehicle = sim.vehicle(3)
            wait_until(lambda: sim.call(lambda: vehicle.armed and vehicle.altitude > ALT - 0.6
                                        and vehicle.mode_name in ("GUIDED", "OFFBOARD")),
                       60.0, "airborne under the agent")
            time.sleep(1.0)
            child.send_signal(signal.SIGINT)
            _, err = child.communicate(timeout=20)
            assert child.returncode == 0, err[-2000:]
            mode, armed, alt = sim.call(lambda: (vehicle.mode_name, vehicle.armed,
                                                 vehicle.altitude))
            assert mode in modes, err[-2000:]
            assert armed
            if exit_action == "hold":
                assert alt > ALT - 1.5  # hovering, not descending
            assert "vehicle left in" in err
        finally:
            if child.poll() is None:
                child.kill()
                child.communicate(timeout=10)


def test_unreachable_vehicle_fails_with_nonzero_exit(tmp_path: Path) -> None:
    cfg = _write_config(tmp_path / "agent.toml", connect_timeout=1.5)
    result = subprocess.run(
        swarm_bridge_cmd("agent", "--config", str(cfg), "--mavlink", "udpout:127.0.0.1:9",
                         "--status", "0"),
        env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "no autopilot heartbeat" in result.stderr
