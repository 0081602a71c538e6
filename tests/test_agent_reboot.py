"""The agent's reboot policy (``agent.on_reboot``) on a fake link: leave the swarm and
stop (default), or take control again and rejoin the flock; a reboot first seen as a
take-over (disarmed, boot mode) asks for the boot clock."""

from __future__ import annotations

import pytest
from fake_link import STARTING_MODE
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_agent_unit import ALT, Flight, make_flight

from swarm_bridge.agent.agent import PILOT_REBOOT_WINDOW
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.link import modes
from swarm_bridge.share.codec import StatusFlags


def reboot(flight: Flight, seen: bool = True) -> None:
    """The vehicle restarts: disarmed on the ground in its boot mode; ``seen``: the link
    has seen its boot clock restart."""
    link = flight.link
    link.armed = False
    link.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
    link.custom_mode = STARTING_MODE[link.flavour]
    flight.fix((0.0, 0.0, 0.0))
    if seen:
        link.reboots += 1


def flocking(flavour: str = modes.ARDUPILOT, **overrides: object) -> Flight:
    flight = make_flight(flavour, **overrides)
    flight.bus.send("start")
    flight.step()
    assert flight.agent.phase is AgentPhase.FLOCKING
    return flight


def test_a_reboot_stops_the_agent_and_it_leaves_the_swarm() -> None:
    flight = flocking()
    agent = flight.agent
    member = agent.publisher.member  # type: ignore[union-attr]
    reboot(flight)
    flight.step()
    assert agent.phase is AgentPhase.REBOOTED and agent.finished
    assert agent.failure is not None
    assert "vehicle 5 rebooted in phase flocking" in agent.failure
    assert "agent.on_reboot = leave" in agent.failure
    assert member.closed  # the liveliness token goes: every neighbour drops it at once
    setpoints, requests, published = (len(flight.link.setpoints), len(flight.link.requests),
                                      len(flight.bus.published))
    for _ in range(40):
        flight.fix((0.0, 0.0, 0.0))
        flight.step()
    assert len(flight.link.setpoints) == setpoints
    assert len(flight.bus.published) == published
    agent.shutdown()
    assert len(flight.link.requests) == requests  # nothing asked of the rebooted vehicle


def test_a_reboot_seen_first_as_a_take_over_asks_for_the_boot_clock() -> None:
    flight = flocking()
    reboot(flight, seen=False)
    flight.step()
    assert flight.agent.phase is AgentPhase.PILOT
    asked = flight.link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)[-1]
    assert asked.params[:2] == (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1e6)
    flight.link.reboots += 1  # SYSTEM_TIME arrived with the boot clock restarted
    flight.step()
    assert flight.agent.phase is AgentPhase.REBOOTED
    flight.agent.shutdown()


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_retake_takes_off_again_and_rejoins_the_flock(flavour: str) -> None:
    flight = flocking(flavour, **{"agent.on_reboot": "retake"})
    agent, link = flight.agent, flight.link
    reboot(flight)
    flight.step()
    assert agent.phase is AgentPhase.CONFIGURING
    climbed = False
    for _ in range(400):
        climbing = link.armed and (flavour == modes.PX4
                                   or link.sent(mavlink.MAV_CMD_NAV_TAKEOFF))
        if climbing and not climbed:
            climbed = True
            link.fly(agent.frame, (0.0, 0.0, ALT), modes.control_mode_name(flavour))
        flight.fix((0.0, 0.0, ALT if climbed else 0.0))
        flight.neighbour(7, (12.0, 0.0, ALT), flags=StatusFlags.FLOCKING | StatusFlags.AIRBORNE)
        flight.step()
        if agent.phase is AgentPhase.FLOCKING:
            break
    assert agent.phase is AgentPhase.FLOCKING, agent.status()
    assert link.armed and link.in_control_mode
    assert agent.failure is None
    agent.shutdown()


def test_retake_while_landing_ends_the_landing() -> None:
    flight = flocking(**{"agent.on_reboot": "retake"})
    flight.bus.send("land")
    flight.step()
    assert flight.agent.phase is AgentPhase.LANDING
    requests = len(flight.link.requests)
    reboot(flight)
    for _ in range(40):
        flight.step()
    assert flight.agent.phase is AgentPhase.DONE
    assert len(flight.link.requests) == requests  # no take-off again after a land
    flight.agent.shutdown()


def test_retake_leaves_a_vehicle_a_pilot_had_before_it_rebooted() -> None:
    flight = flocking(**{"agent.on_reboot": "retake"})
    flight.link.custom_mode = flight.link.mode_number("LOITER")  # a pilot takes it
    flight.step()
    assert flight.agent.phase is AgentPhase.PILOT
    for _ in range(round(2 * PILOT_REBOOT_WINDOW / flight.agent.period)):
        flight.step()
    reboot(flight)
    flight.step()
    assert flight.agent.phase is AgentPhase.REBOOTED
    assert "a pilot had it" in (flight.agent.failure or "")
    flight.agent.shutdown()
