"""The agent on a fake link and a fake bus: the control tick (bad neighbour data never
reaches a setpoint), swarm commands moving the phase, the tick schedule, pilot take-over,
duplicate sysids, the exit procedure, and a refusal while taking control."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fake_bus import FakeBus
from fake_link import FakeLink
from law_support import config_law
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.batch import LawBatch
from swarm_bridge.agent.control import altitude_hold, hold_command, law_with_goal
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.tick import BrakeCause
from swarm_bridge.config import load_config
from swarm_bridge.frames import GlobalFix
from swarm_bridge.link import modes
from swarm_bridge.link.interface import AutopilotLink
from swarm_bridge.link.setpoint_form import MAX_LEAD, MAX_OFFSET
from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags

ALT = 10.0


@dataclasses.dataclass
class Flight:
    """An agent over a fake link and bus, stepped one control period at a time."""

    agent: Agent
    link: FakeLink
    bus: FakeBus
    t: float
    first: int = 0

    def step(self, dt: float | None = None) -> None:
        self.t += self.agent.period if dt is None else dt
        self.agent.step(self.t)

    def until(self, phase: AgentPhase, steps: int = 200) -> None:
        for _ in range(steps):
            if self.agent.phase is phase:
                return
            self.step()
        raise AssertionError(f"not {phase.value} after {steps} steps: {self.agent.status()}")

    @property
    def sent(self) -> list[np.ndarray]:
        """Setpoints (NED m/s^2) sent since the flight was handed to the test."""
        return self.link.setpoints[self.first:]

    def fix(self, enu: tuple[float, float, float],
            vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.link.set_fix(self.agent.frame, enu, vel, at=self.t)

    def neighbour(self, sysid: int, pos: tuple[float, float, float],
                  vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  flags: StatusFlags = StatusFlags.AIRBORNE, age: float = 0.0) -> None:
        """A neighbour state measured ``age`` s before the flight's time."""
        rec = StateRecord(sysid, 1, self.t - age, pos, vel, flags, Flavour.PX4, "OFFBOARD")
        self.bus.records[sysid] = Received(rec, self.t)


def make_flight(flavour: str = modes.ARDUPILOT, **overrides: Any) -> Flight:
    """An agent that took over a vehicle already flying at ENU (0, 0, 10), READY."""
    values = {"swarm.altitude": ALT, "agent.command_timeout": 0.05, "agent.command_retries": 0}
    values.update(overrides)
    config = load_config(None, values)
    link, bus = FakeLink(flavour, sysid=5), FakeBus()
    link.params["GUID_OPTIONS"] = 48.0
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.fly(agent.frame, (0.0, 0.0, ALT), modes.control_mode_name(flavour))
    flight = Flight(agent, link, bus, time.time())
    flight.until(AgentPhase.READY)
    return flight


@pytest.fixture
def ready() -> Iterator[Flight]:
    flight = make_flight()
    flight.first = len(flight.link.setpoints)
    yield flight
    flight.agent.shutdown()


@pytest.fixture
def flying(ready: Flight) -> Flight:
    """The agent FLOCKING after the swarm's start."""
    ready.bus.send("start")
    ready.step()
    assert ready.agent.phase is AgentPhase.FLOCKING
    ready.first = len(ready.link.setpoints)
    return ready


def test_the_fake_link_has_the_link_interface() -> None:
    assert isinstance(FakeLink(), AutopilotLink)


def test_flock_tick_sends_finite_ned_setpoint_and_publishes(flying: Flight) -> None:
    flying.neighbour(7, (20.0, 0.0, ALT))
    flying.step()
    sent = flying.sent
    assert len(sent) == 1 and np.all(np.isfinite(sent[0]))
    # a neighbour 20 m east pulls toward x_j - d n = 8 m east: NED north ~0, east > 0
    assert sent[0][1] > 0.5 and abs(sent[0][0]) < 1e-9
    assert abs(sent[0][2]) < 1e-9  # at the flight altitude, at rest: no vertical command
    published = flying.bus.published[-1]
    assert published.flags & StatusFlags.FLOCKING and published.flags & StatusFlags.IN_CONTROL
    assert published.position == pytest.approx((0.0, 0.0, ALT), abs=1e-6)
    assert flying.agent.stats.neighbour_ages
    assert flying.agent.stats.setpoints_sent == len(flying.link.setpoints)


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_px4_gets_the_feed_forward_form_and_ardupilot_the_acceleration(flavour: str) -> None:
    flight = make_flight(flavour)
    try:
        flight.bus.send("start")
        flight.step()
        flight.fix((1.0, 2.0, ALT), (0.5, 0.0, 0.0))
        flight.neighbour(7, (20.0, 0.0, ALT))
        targets = len(flight.link.global_targets)
        flight.first = len(flight.link.setpoints)
        flight.step()
        assert len(flight.sent) == 1
        if flavour == modes.ARDUPILOT:
            assert flight.link.global_targets == []
            return
        assert len(flight.link.global_targets) == targets + 1
        point, velocity_ned, accel_ned = flight.link.global_targets[-1]
        np.testing.assert_allclose(accel_ned, flight.sent[0])
        assert accel_ned[1] > 0.5  # the neighbour 20 m east pulls east
        # the reference is kept near the measured state (1 m east, 2 m north, 0.5 m/s east)
        offset = flight.agent.frame.to_enu(*point) - np.array([1.0, 2.0, ALT])
        assert np.all(np.abs(offset) <= MAX_OFFSET + 1e-3)
        assert np.all(np.abs(velocity_ned - [0.0, 0.5, 0.0]) <= MAX_LEAD + 1e-9)
    finally:
        flight.agent.shutdown()


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 10.0), (math.inf, 1.0, 10.0),
                                 (-math.inf, math.nan, math.nan)])
def test_non_finite_neighbour_never_reaches_a_setpoint(flying: Flight, bad: tuple) -> None:
    flying.neighbour(7, bad, (math.nan, 0.0, 0.0))
    flying.neighbour(8, (15.0, 0.0, ALT))
    for _ in range(3):
        flying.step()
    assert len(flying.sent) == 3 and all(np.all(np.isfinite(s)) for s in flying.sent)
    assert flying.agent.stats.neighbours_dropped >= 1


def test_non_finite_command_is_skipped_and_counted(flying: Flight, monkeypatch: Any) -> None:
    import swarm_bridge.agent.tick as tick_module
    monkeypatch.setattr(tick_module, "horizontal_command",
                        lambda law, own, others, margin=None, centroid=None:
                        np.array([math.nan, 0.0]))
    skipped = flying.agent.stats.setpoints_skipped
    flying.step()
    assert flying.sent == [] and flying.agent.stats.setpoints_skipped == skipped + 1


def test_implausible_own_telemetry_gives_no_setpoint(flying: Flight) -> None:
    flying.link.fix = GlobalFix(48.0, 2.0, 1e9, 0.0, np.zeros(3), 1.0)  # 1e9 m altitude
    flying.step()
    assert flying.sent == []


def test_stale_own_fix_brakes_through_the_autopilot_until_a_fresh_fix(
        flying: Flight, caplog: pytest.LogCaptureFixture) -> None:
    agent, link = flying.agent, flying.link
    flying.neighbour(7, (20.0, 0.0, ALT))
    stale = agent.stats.stale_own
    link.fix_received = time.monotonic() - 10.0
    for _ in range(3):  # repeated at every tick while the fix is stale, one brake counted
        flying.neighbour(7, (20.0, 0.0, ALT))
        flying.step()
    assert flying.sent == [] and agent.stats.stale_own == stale + 3
    assert len(link.velocities) == 3 and all(np.all(v == 0.0) for v in link.velocities)
    assert agent.controller.brake_cause is BrakeCause.OWN_FIX
    assert agent.stats.brake_causes == {"stale-own-fix": 1} and agent.stats.brakes == 1
    assert agent.stats.brake_setpoints == 3
    assert "braking=stale-own-fix" in agent.status()
    assert any("braking to a hover through the autopilot" in r.getMessage()
               for r in caplog.records)
    flying.fix((0.0, 0.0, ALT))
    flying.neighbour(7, (20.0, 0.0, ALT))
    flying.step()
    assert len(flying.sent) == 1 and flying.sent[0][1] > 0.5  # flocking toward the neighbour
    assert len(link.velocities) == 3 and not agent.controller.braking
    assert any("fresh own fix again" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_a_late_tick_brakes_once_and_the_next_on_time_tick_flies_on(
        flavour: str, caplog: pytest.LogCaptureFixture) -> None:
    flight = make_flight(flavour)
    try:
        agent, link = flight.agent, flight.link
        flight.bus.send("start")
        flight.step()
        flight.first = len(link.setpoints)
        bound = agent.acfg.max_lateness * agent.period
        flight.fix((0.0, 0.0, ALT), (1.0, 0.0, 0.0))
        flight.neighbour(7, (20.0, 0.0, ALT))
        flight.step()
        assert len(flight.sent) == 1 and not agent.controller.braking
        flight.first = len(link.setpoints)
        ticks, missed = agent.stats.ticks, agent.stats.missed_ticks
        brakes, stops = agent.stats.brakes, len(link.velocities)
        flight.fix((0.0, 0.0, ALT), (1.0, 0.0, 0.0))
        flight.neighbour(7, (20.0, 0.0, ALT))
        flight.step(bound + 3.0 * agent.period)  # the process stalled: deadlines missed
        # one tick for the whole stall, no burst of catch-up setpoints: a single brake
        assert agent.stats.ticks == ticks + 1 and agent.stats.missed_ticks > missed
        assert flight.sent == [] and len(link.velocities) == stops + 1
        assert agent.controller.brake_cause is BrakeCause.LATE_TICK
        assert agent.stats.brakes == brakes + 1 and agent.stats.brake_causes["late-tick"] == 1
        assert any("s late (agent.max_lateness" in r.getMessage() for r in caplog.records)
        targets = len(link.global_targets)
        flight.fix((0.5, 0.0, ALT), (0.2, 0.0, 0.0))
        flight.neighbour(7, (20.0, 0.0, ALT))
        flight.step()
        assert len(flight.sent) == 1 and len(link.velocities) == stops + 1
        assert not agent.controller.braking
        assert any("ticks on time again" in r.getMessage() for r in caplog.records)
        if flavour == modes.PX4:  # the feed-forward reference restarts at the measurement
            point, velocity_ned, _ = link.global_targets[targets]
            # at the measured state, advanced to the tick (0.2 m/s for at most a period)
            np.testing.assert_allclose(agent.frame.to_enu(*point), [0.5, 0.0, ALT], atol=0.02)
            np.testing.assert_allclose(velocity_ned, [0.0, 0.2, 0.0], atol=1e-9)
    finally:
        flight.agent.shutdown()


def test_a_batched_command_computed_too_late_is_a_brake(
        flying: Flight, monkeypatch: pytest.MonkeyPatch) -> None:
    agent = flying.agent
    flying.neighbour(7, (20.0, 0.0, ALT))
    batch = LawBatch()
    flying.t += agent.period
    agent.step(flying.t, batch)  # the decision, left in the batch
    assert flying.sent == [] and flying.link.velocities == []
    decided = flying.t
    # the host starved before it ran the batch: the command would go out 1 s late
    monkeypatch.setattr(time, "time", lambda: decided + 1.0)
    batch.run()
    assert flying.sent == [] and len(flying.link.velocities) == 1
    assert agent.controller.brake_cause is BrakeCause.LATE_TICK


def test_a_tick_late_within_the_bound_flies_its_command(flying: Flight) -> None:
    agent = flying.agent
    flying.neighbour(7, (20.0, 0.0, ALT))
    flying.step((agent.acfg.max_lateness - 1.0) * agent.period)
    assert len(flying.sent) == 1 and flying.link.velocities == []
    assert not agent.controller.braking


def test_swarm_commands_move_the_phase(flying: Flight) -> None:
    agent = flying.agent
    flying.bus.send("hold")
    flying.step()
    assert agent.phase is AgentPhase.HOLDING
    flying.bus.send("goto", (40.0, 40.0))
    flying.bus.send("start")
    flying.step()
    assert agent.phase is AgentPhase.FLOCKING
    assert agent.law.goal == pytest.approx([40.0, 40.0, 0.0, 0.0])
    # alone, the command points toward the destination (north-east): NED x and y > 0
    assert flying.sent[-1][0] > 0 and flying.sent[-1][1] > 0


def test_start_before_the_vehicle_is_ready_is_kept() -> None:
    link, bus = FakeLink(modes.PX4), FakeBus()
    agent = Agent(load_config(None, {"swarm.altitude": ALT}), link, bus)  # type: ignore[arg-type]
    bus.send("start")
    flight = Flight(agent, link, bus, time.time())
    link.fly(agent.frame, (0.0, 0.0, ALT), "OFFBOARD")
    flight.until(AgentPhase.FLOCKING)
    agent.shutdown()


def test_late_joiner_follows_a_flock_already_flying(ready: Flight) -> None:
    ready.neighbour(7, (20.0, 0.0, ALT))  # airborne, waiting too
    ready.step()
    assert ready.agent.phase is AgentPhase.READY
    ready.neighbour(7, (20.0, 0.0, ALT), flags=StatusFlags.AIRBORNE | StatusFlags.FLOCKING)
    ready.step()  # it looks once per control period
    assert ready.agent.phase is AgentPhase.FLOCKING


def test_holding_brakes_toward_the_hold_point(flying: Flight) -> None:
    flying.bus.send("hold")
    flying.step()
    flying.fix((3.0, 0.0, ALT), (1.0, 0.0, 0.0))  # drifted 3 m east, moving east
    flying.step()
    assert flying.sent[-1][1] < 0  # NED east component pushes back west


def test_pilot_mode_change_stops_commanding_next_tick(flying: Flight) -> None:
    flying.step()
    assert len(flying.sent) == 1
    flying.link.custom_mode = flying.link.mode_number("LOITER")  # set by someone else
    flying.step()
    assert flying.agent.phase is AgentPhase.PILOT and len(flying.sent) == 1
    flying.step()
    assert len(flying.sent) == 1
    assert flying.bus.published[-1].flags & StatusFlags.PILOT_OVERRIDE
    flying.agent.shutdown()
    assert flying.link.modes_asked() == []  # nothing is asked of a pilot's vehicle


def test_disarm_by_someone_else_is_a_take_over(flying: Flight) -> None:
    flying.link.armed = False
    flying.step()
    assert flying.agent.phase is AgentPhase.PILOT and flying.sent == []


def test_late_ticks_are_counted(flying: Flight) -> None:
    stats = flying.agent.stats
    ticks, late = stats.ticks, stats.late_ticks
    t = flying.t + flying.agent.period  # the next deadline
    agent = flying.agent
    agent.step(t)
    agent.step(t + 0.05)  # on time
    agent.step(t + 0.10 + 0.03)  # 30 ms late at 20 Hz: late (more than half a period)
    assert stats.ticks == ticks + 3 and stats.late_ticks == late + 1
    missed = stats.missed_ticks
    agent.step(t + 0.40)  # several periods missed
    assert stats.missed_ticks >= missed + 4


def test_altitude_hold_pd() -> None:
    assert altitude_hold(10.0, 0.0, 10.0, 1.0, 2.0, 3.0) == 0.0
    assert altitude_hold(0.0, 0.0, 10.0, 1.0, 2.0, 3.0) == 3.0  # clipped
    assert altitude_hold(9.0, 1.0, 10.0, 1.0, 2.0, 3.0) == pytest.approx(-1.0)


def test_holding_vehicle_keeps_clear_of_an_approaching_neighbour() -> None:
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


@pytest.mark.parametrize("age", [0.0, 0.8])
def test_an_old_neighbour_state_makes_the_filter_keep_more_distance(age: float) -> None:
    east: dict[bool, float] = {}
    for with_margin in (True, False):
        flight = make_flight(**{"safety.enabled": True, "agent.age_margin": with_margin})
        try:
            flight.bus.send("start")
            flight.step()
            flight.first = len(flight.link.setpoints)
            # 8.5 m east, at rest as last heard: nearer than d, farther than Ds + margin
            flight.neighbour(7, (8.5, 0.0, ALT), age=age)
            flight.step()
            assert len(flight.sent) == 1 and np.all(np.isfinite(flight.sent[0]))
            east[with_margin] = float(flight.sent[0][1])  # NED east, m/s^2
        finally:
            flight.agent.shutdown()
    if age == 0.0:  # a fresh state (the own fix one tick old): the same command, nearly
        assert east[True] == pytest.approx(east[False], abs=0.2)
    else:  # it may have come 1.6 m nearer and be closing at 4 m/s: back away harder
        assert east[True] < east[False] - 0.5


def test_another_agent_with_our_sysid_is_reported(flying: Flight) -> None:
    flying.step()
    flying.bus.records[5] = Received(flying.bus.published[-1], flying.t)  # our own, echoed
    flying.step()
    assert flying.agent.stats.impostor_states == 0
    flying.neighbour(5, (30.0, 0.0, ALT))  # someone else flies as sysid 5
    flying.step()
    assert flying.agent.stats.impostor_states == 1


@pytest.mark.parametrize("flavour,exit_action,expected", [
    (modes.ARDUPILOT, "hold", "BRAKE"),
    (modes.PX4, "hold", "HOLD"),
    (modes.ARDUPILOT, "land", "LAND"),
])
def test_shutdown_leaves_the_vehicle_in_its_exit_mode(flavour: str, exit_action: str,
                                                      expected: str) -> None:
    flight = make_flight(flavour, **{"agent.exit_action": exit_action})
    flight.bus.send("start")
    flight.until(AgentPhase.FLOCKING)
    shutdown_agents([flight.agent])
    assert flight.link.mode == expected and flight.link.armed
    assert flight.agent.shut and flight.link.closed
    assert flight.bus.published and not flight.agent.commanding


def test_refused_brake_falls_back_to_loiter(ready: Flight) -> None:
    ready.link.refuse(mavlink.MAV_CMD_DO_SET_MODE)
    ready.agent.shutdown()
    assert ready.link.modes_asked()[-2:] == ["BRAKE", "LOITER"]
    assert ready.link.mode == "LOITER"


def test_shutdown_on_the_ground_disarms(ready: Flight) -> None:
    ready.link.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
    ready.agent.shutdown()
    assert not ready.link.armed
    assert ready.link.sent(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)[-1].params[0] == 0.0


def test_swarm_land_lands_then_done(ready: Flight) -> None:
    ready.link.refuse(mavlink.MAV_CMD_DO_SET_MODE)  # LAND mode refused: NAV_LAND instead
    ready.bus.send("land")
    ready.step()
    assert ready.agent.phase is AgentPhase.LANDING
    for _ in range(3):
        ready.step()
    assert ready.link.sent(mavlink.MAV_CMD_NAV_LAND)
    assert ready.sent == []  # no setpoint while landing
    ready.link.armed = False  # touched down, disarmed
    ready.step()
    assert ready.agent.phase is AgentPhase.DONE and ready.agent.finished


def test_refused_arm_fails_the_agent_with_the_reason() -> None:
    link, bus = FakeLink(modes.ARDUPILOT), FakeBus()
    config = load_config(None, {"swarm.altitude": ALT})
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.set_fix(agent.frame, (0.0, 0.0, 0.0))
    link.refuse(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED)
    flight = Flight(agent, link, bus, time.time())
    flight.until(AgentPhase.FAILED)
    assert agent.failure is not None and "MAV_CMD_COMPONENT_ARM_DISARM refused" in agent.failure
    assert agent.finished and link.sent(mavlink.MAV_CMD_NAV_TAKEOFF) == []
    agent.shutdown()
    assert link.closed


def test_unknown_autopilot_fails() -> None:
    link, bus = FakeLink("unknown"), FakeBus()
    agent = Agent(load_config(None), link, bus)  # type: ignore[arg-type]
    agent.step()
    assert agent.phase is AgentPhase.FAILED and "neither ArduPilot" in (agent.failure or "")
    agent.shutdown()


def test_no_heartbeat_fails_after_connect_timeout() -> None:
    link, bus = FakeLink(), FakeBus()
    link.heard_sysid = None
    agent = Agent(load_config(None, {"agent.connect_timeout": 1.0}), link,  # type: ignore[arg-type]
                  bus)
    agent.step(time.time())
    assert agent.phase is AgentPhase.CONNECTING
    agent.step(time.time() + 2.0)
    assert agent.phase is AgentPhase.FAILED and "no autopilot heartbeat" in (agent.failure or "")
    agent.shutdown()


def test_the_status_line_and_the_failure_give_the_autopilots_reason() -> None:
    link, bus = FakeLink(modes.ARDUPILOT), FakeBus()
    config = load_config(None, {"swarm.altitude": ALT, "agent.arm_timeout": 4.0})
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.set_fix(agent.frame, (0.0, 0.0, 0.0))
    link.refuse(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_FAILED, times=100,
                text="Arm: Need Position Estimate")
    flight = Flight(agent, link, bus, time.time())
    lines = []
    for _ in range(200):
        flight.step()
        lines.append(agent.status())
        if agent.finished:
            break
    assert agent.phase is AgentPhase.FAILED
    assert any('step=arm reason="Arm: Need Position Estimate"' in line for line in lines)
    assert "Arm: Need Position Estimate" in (agent.failure or "")
    assert len(link.sent(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)) <= 4.0 / 2.0 + 1
    agent.shutdown()


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_a_vehicle_far_from_the_swarm_origin_fails_at_once_naming_the_distance(
        flavour: str) -> None:
    # the swarm origin in Paris, the vehicle at vehicle-sim's default home near Canberra
    config = load_config(None, {"swarm.origin": [48.8566, 2.3522, 35.0]})
    link, bus = FakeLink(flavour, sysid=5), FakeBus()
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.fix = GlobalFix(-35.363261, 149.165230, 584.0, 0.0, np.zeros(3), 1.0)
    link.fix_time = t = time.time()
    link.fix_received = time.monotonic()
    for _ in range(5):
        t += agent.period
        link.fix_time = t
        agent.step(t)
    assert agent.phase is AgentPhase.FAILED
    assert agent.failure is not None
    assert "16," in agent.failure and "km from swarm.origin" in agent.failure
    assert "agent.max_origin_distance = 10 km" in agent.failure
    assert not link.setpoints and not link.armed
    agent.shutdown()


@pytest.mark.parametrize(("limit", "phase"), [(10_000.0, AgentPhase.READY),
                                              (2_000.0, AgentPhase.FAILED)])
def test_max_origin_distance_is_the_limit(limit: float, phase: AgentPhase) -> None:
    config = load_config(None, {"agent.max_origin_distance": limit, "swarm.altitude": ALT})
    link, bus = FakeLink(modes.ARDUPILOT, sysid=5), FakeBus()
    link.params["GUID_OPTIONS"] = 48.0
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.fly(agent.frame, (3_000.0, 0.0, ALT), "GUIDED")
    flight = Flight(agent, link, bus, time.time())
    for _ in range(50):
        flight.step()
        link.set_fix(agent.frame, (3_000.0, 0.0, ALT), at=flight.t)
    assert agent.phase is phase
    if phase is AgentPhase.FAILED:
        assert agent.failure is not None and "3.0 km from swarm.origin" in agent.failure
    agent.shutdown()


def test_stale_neighbour_states_brake_to_a_hover_and_fresh_ones_resume_the_flock(
        flying: Flight, caplog: pytest.LogCaptureFixture) -> None:
    flight = flying
    timeout = flight.agent.acfg.neighbour_timeout
    moving = (3.0, 0.0, 0.0)  # m/s east: a flock on the move

    def tick(fresh: bool) -> np.ndarray:
        flight.fix(tuple(flight.agent.position if flight.agent.position is not None
                         else (0.0, 0.0, ALT)), moving)
        if fresh:
            flight.neighbour(7, (8.0, 0.0, ALT), moving, StatusFlags.FLOCKING)
        flight.step()
        return flight.sent[-1]

    flocking = [tick(fresh=True) for _ in range(10)]
    assert not flight.agent.controller.braking
    # the router dies: the neighbour's last state ages; within the timeout the flock goes on
    steps = int(timeout / flight.agent.period)
    for _ in range(steps - 2):
        tick(fresh=False)
    assert not flight.agent.controller.braking
    braking = [tick(fresh=False) for _ in range(10)]
    assert flight.agent.controller.braking
    assert "braking=stale-neighbours" in flight.agent.status()
    assert any("braking to a hover" in r.getMessage() for r in caplog.records)
    # braking opposes the motion (east = NED y), hovering where braking began
    assert braking[-1][1] < 0.0
    assert not np.allclose(braking[-1], flocking[-1])
    assert flight.agent.phase is AgentPhase.FLOCKING
    for _ in range(3):  # a step may fall just short of the next tick's deadline
        tick(fresh=True)
    assert not flight.agent.controller.braking
    assert any("flocking resumed" in r.getMessage() for r in caplog.records)
    assert flight.agent.stats.brakes == 1


def test_a_lone_vehicle_swarm_never_brakes_for_neighbours() -> None:
    flight = make_flight(**{"swarm.n": 1})
    flight.bus.send("start")
    for _ in range(60):
        flight.fix((0.0, 0.0, ALT))
        flight.step()
    assert flight.agent.phase is AgentPhase.FLOCKING
    assert not flight.agent.controller.braking
    flight.agent.shutdown()


def test_a_near_neighbour_too_old_for_the_filter_brakes_through_the_autopilot(
        flying: Flight, caplog: pytest.LogCaptureFixture) -> None:
    flight, agent = flying, flying.agent
    too_old = agent.acfg.max_age + 0.5
    flight.neighbour(7, (25.0, 0.0, ALT), age=too_old)  # within old_neighbour_range (30 m)
    flight.neighbour(8, (-14.0, 0.0, ALT))  # fresh: the neighbourhood is not silent
    flight.step()
    assert agent.controller.brake_cause is BrakeCause.OLD_NEIGHBOUR
    assert agent.stats.brake_causes == {"old-neighbour": 1} and agent.stats.brake_setpoints == 1
    assert flight.link.velocities and not np.any(flight.link.velocities[-1])
    assert any("neighbour 7 25.0 m away" in r.getMessage() for r in caplog.records)
    flight.neighbour(7, (25.0, 0.0, ALT))  # heard again
    flight.neighbour(8, (-14.0, 0.0, ALT))
    flight.step()
    assert not agent.controller.braking and flight.sent  # flocking again


@pytest.mark.parametrize("overrides", [{"agent.old_neighbour_range": 0.0},
                                       {"agent.old_neighbour_range": 20.0}])
def test_an_old_neighbour_out_of_range_or_with_the_brake_off_does_not_brake(
        overrides: dict[str, float]) -> None:
    flight = make_flight(**overrides)
    try:
        flight.bus.send("start")
        flight.step()
        flight.neighbour(7, (25.0, 0.0, ALT), age=flight.agent.acfg.max_age + 0.5)
        flight.neighbour(8, (-14.0, 0.0, ALT))
        flight.first = len(flight.link.setpoints)
        flight.step()
        assert not flight.agent.controller.braking and len(flight.sent) == 1
    finally:
        flight.agent.shutdown()
