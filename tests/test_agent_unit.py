"""The agent's control tick and scheduler without a vehicle: bad neighbour data never
reaches a setpoint, swarm commands move the phase, late ticks are counted.

The link is opened towards a port nobody listens on; the tests put the telemetry the link
would have decoded straight into it.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from law_support import config_law

from swarm_bridge.agent.agent import Agent, AgentPhase
from swarm_bridge.agent.control import altitude_hold
from swarm_bridge.config import load_config
from swarm_bridge.frames import GlobalFix, SwarmFrame
from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags
from swarm_bridge.share.command import SwarmCommand


class FakeMember:
    def __init__(self, bus: FakeBus, sysid: int) -> None:
        self.bus, self.sysid, self.closed = bus, sysid, False

    def publish(self, record: StateRecord) -> None:
        self.bus.published.append(record)

    def close(self) -> None:
        self.closed = True


class FakeBus:
    swarm = "unit"

    def __init__(self) -> None:
        self.records: dict[int, Received] = {}
        self.published: list[StateRecord] = []
        self.commands: list[SwarmCommand] = []

    def command_cursor(self) -> int:
        return len(self.commands)

    def commands_since(self, cursor: int) -> tuple[list[SwarmCommand], int]:
        return self.commands[cursor:], len(self.commands)

    def latest(self) -> dict[int, Received]:
        return dict(self.records)

    def state(self, sysid: int) -> Received | None:
        return self.records.get(sysid)

    def member(self, sysid: int) -> FakeMember:
        return FakeMember(self, sysid)

    def send(self, kind: str, target: tuple[float, float] | None = None) -> None:
        self.commands.append(SwarmCommand(kind, target, len(self.commands), time.time()))


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def flying() -> Iterator[tuple[Agent, FakeBus, list[np.ndarray]]]:
    """An agent in FLOCKING over a fake link whose vehicle is at ENU (0, 0, 10)."""
    config = load_config(None, {"swarm.altitude": 10.0, "agent.command_timeout": 0.05,
                                "agent.command_retries": 0})
    bus = FakeBus()
    agent = Agent(config, f"udpout:127.0.0.1:{_free_udp_port()}", bus, sysid=5)  # type: ignore[arg-type]
    sent: list[np.ndarray] = []
    agent.link.send_accel_ned = lambda a: sent.append(np.array(a))  # type: ignore[method-assign]
    link = agent.link
    link.target_system, link.flavour, link.custom_mode, link.armed = 5, "ardupilot", 4, True
    link.last_heartbeat = time.monotonic() + 3600.0
    set_fix(agent, (0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
    agent.sysid = 5
    agent.member = bus.member(5)  # type: ignore[assignment]
    from swarm_bridge.share.neighbours import NeighbourTable
    agent.table = NeighbourTable(5, 1.0, 0.5)
    agent.phase = AgentPhase.FLOCKING
    agent._commanding = agent._in_control = True
    agent._phase_offset = 0.0  # tick on the first step
    try:
        yield agent, bus, sent
    finally:
        agent.shutdown()


def set_fix(agent: Agent, enu: tuple[float, float, float], vel_enu: tuple[float, ...]) -> None:
    frame = SwarmFrame.from_origin(agent.config.swarm.origin)
    lat, lon, alt = frame.to_geodetic(np.array(enu))
    link = agent.link
    link.fix = GlobalFix(lat, lon, alt, enu[2], np.array([vel_enu[1], vel_enu[0], -vel_enu[2]]),
                         1.0)
    link.fix_received = time.monotonic() + 3600.0
    link.fix_time = time.time()


def neighbour(sysid: int, pos: tuple[float, float, float],
              vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Received:
    now = time.time()
    rec = StateRecord(sysid, 1, now, pos, vel, StatusFlags.AIRBORNE, Flavour.PX4, "OFFBOARD")
    return Received(rec, now)


def test_flock_tick_sends_finite_ned_setpoint_and_publishes(flying: Any) -> None:
    agent, bus, sent = flying
    bus.records[7] = neighbour(7, (20.0, 0.0, 10.0))
    agent.step()
    assert len(sent) == 1 and np.all(np.isfinite(sent[0]))
    # a neighbour 20 m east pulls toward x_j - d n = 8 m east: NED north ~0, east > 0
    assert sent[0][1] > 0.5 and abs(sent[0][0]) < 1e-9
    assert abs(sent[0][2]) < 1e-9  # at the flight altitude, at rest: no vertical command
    assert bus.published and bus.published[-1].flags & StatusFlags.FLOCKING
    assert bus.published[-1].position == pytest.approx((0.0, 0.0, 10.0), abs=1e-6)
    assert agent.stats.neighbour_ages and agent.stats.setpoints_sent == 1


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 10.0), (math.inf, 1.0, 10.0),
                                 (-math.inf, math.nan, math.nan)])
def test_non_finite_neighbour_never_reaches_a_setpoint(flying: Any, bad: tuple) -> None:
    agent, bus, sent = flying
    bus.records[7] = neighbour(7, bad, (math.nan, 0.0, 0.0))
    bus.records[8] = neighbour(8, (15.0, 0.0, 10.0))
    for _ in range(3):
        agent._next_tick = None
        agent.step()
    assert sent and all(np.all(np.isfinite(s)) for s in sent)
    assert agent.stats.neighbours_dropped >= 1


def test_non_finite_command_is_skipped_and_counted(flying: Any, monkeypatch: Any) -> None:
    agent, _bus, sent = flying
    import swarm_bridge.agent.agent as agent_module
    monkeypatch.setattr(agent_module, "horizontal_command",
                        lambda law, own, others: np.array([math.nan, 0.0]))
    agent.step()
    assert sent == [] and agent.stats.setpoints_skipped == 1


def test_implausible_own_telemetry_gives_no_setpoint(flying: Any) -> None:
    agent, _, sent = flying
    set_fix(agent, (0.0, 0.0, 10.0), (0.0, 0.0, 0.0))
    agent.link.fix = GlobalFix(48.0, 2.0, 1e9, 0.0, np.zeros(3), 1.0)  # 1e9 m altitude
    agent.step()
    assert sent == []


def test_stale_own_fix_gives_no_setpoint(flying: Any) -> None:
    agent, _, sent = flying
    agent.link.fix_received = time.monotonic() - 10.0
    agent.step()
    assert sent == [] and agent.stats.stale_own == 1


def test_swarm_commands_move_the_phase(flying: Any) -> None:
    agent, bus, sent = flying
    bus.send("hold")
    agent.step()
    assert agent.phase is AgentPhase.HOLDING
    bus.send("goto", (40.0, 40.0))
    bus.send("start")
    agent._next_tick = None
    agent.step()
    assert agent.phase is AgentPhase.FLOCKING
    assert agent.law.goal == pytest.approx([40.0, 40.0, 0.0, 0.0])
    # alone, the command points toward the destination (north-east): NED x and y > 0
    assert sent[-1][0] > 0 and sent[-1][1] > 0


def test_late_joiner_follows_a_flock_already_flying(flying: Any) -> None:
    agent, bus, _ = flying
    agent.phase = AgentPhase.READY  # airborne and waiting for a start it never heard
    bus.records[7] = neighbour(7, (20.0, 0.0, 10.0))  # airborne, waiting too
    agent.step()
    assert agent.phase is AgentPhase.READY
    rec = bus.records[7].record
    flags = StatusFlags.AIRBORNE | StatusFlags.FLOCKING
    bus.records[7] = Received(dataclasses.replace(rec, flags=flags), time.time())
    agent.step(time.time() + agent.period)  # it looks once per control period
    assert agent.phase is AgentPhase.FLOCKING


def test_holding_brakes_toward_the_hold_point(flying: Any) -> None:
    agent, bus, sent = flying
    bus.send("hold")
    agent.step()
    set_fix(agent, (3.0, 0.0, 10.0), (1.0, 0.0, 0.0))  # drifted 3 m east, moving east
    agent._next_tick = None
    agent.step()
    assert sent[-1][1] < 0  # NED east component pushes back west


def test_pilot_mode_change_stops_commanding_next_tick(flying: Any) -> None:
    agent, _, sent = flying
    agent.step()
    assert len(sent) == 1
    agent.link.custom_mode = 5  # LOITER, set by someone else
    agent._next_tick = None
    agent.step()
    assert agent.phase is AgentPhase.PILOT and len(sent) == 1
    agent._next_tick = None
    agent.step()
    assert len(sent) == 1
    assert agent.member.bus.published[-1].flags & StatusFlags.PILOT_OVERRIDE


def test_late_ticks_are_counted(flying: Any) -> None:
    agent, _, _ = flying
    t = time.time()
    agent.step(t)
    agent.step(t + 0.05)  # on time
    agent.step(t + 0.10 + 0.03)  # 30 ms late at 20 Hz: late (more than half a period)
    assert agent.stats.ticks == 3 and agent.stats.late_ticks == 1
    agent.step(t + 0.40)  # several periods missed
    assert agent.stats.missed_ticks >= 4


def test_altitude_hold_pd() -> None:
    assert altitude_hold(10.0, 0.0, 10.0, 1.0, 2.0, 3.0) == 0.0
    assert altitude_hold(0.0, 0.0, 10.0, 1.0, 2.0, 3.0) == 3.0  # clipped
    assert altitude_hold(9.0, 1.0, 10.0, 1.0, 2.0, 3.0) == pytest.approx(-1.0)


def test_holding_vehicle_keeps_clear_of_an_approaching_neighbour() -> None:
    from swarm_bridge.agent.control import hold_command, law_with_goal

    config = load_config(None, {"safety.enabled": True})
    hold_law = law_with_goal(config_law(config), np.zeros(2))
    own = np.zeros(4)  # at the hold point, at rest
    alone = hold_command(hold_law, own, np.empty((0, 4)))
    assert np.allclose(alone, 0.0)
    incoming = np.array([[7.0, 0.0, -3.0, 0.0]])  # 7 m east, closing at 3 m/s
    dodge = hold_command(hold_law, own, incoming)
    assert np.all(np.isfinite(dodge)) and dodge[0] < -0.5  # backs away west
    unfiltered = law_with_goal(config_law(load_config(None)), np.zeros(2))
    assert np.allclose(hold_command(unfiltered, own, incoming), 0.0)


def test_another_agent_with_our_sysid_is_reported(flying: Any) -> None:
    agent, bus, _ = flying
    agent.step()
    bus.records[5] = Received(bus.published[-1], time.time())  # our own state, echoed
    agent._next_tick = None
    agent.step()
    assert agent.stats.impostor_states == 0
    bus.records[5] = neighbour(5, (30.0, 0.0, 10.0))  # someone else flies as sysid 5
    agent._next_tick = None
    agent.step()
    assert agent.stats.impostor_states == 1
