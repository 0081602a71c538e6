"""The live agent's agreed centroid estimate, on a fake link and bus: one consensus step
per tick with the neighbours' records, the command navigating by it, the record
published with the state; an agent among older peers (no records) flies by its own
estimate; a new stretch of flocking starts from its own position; a batch of agents with
agreed estimates gets the commands computed one by one."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
from fake_bus import FakeBus
from fake_link import FakeLink
from hypothesis import given, settings
from hypothesis import strategies as st
from law_support import config_law
from test_agent_unit import ALT, Flight

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.batch import LawBatch
from swarm_bridge.agent.control import horizontal_command
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.tick import Decision
from swarm_bridge.config import load_config
from swarm_bridge.flock.centroid import agent_consensus_step, consensus_step, sight_weights
from swarm_bridge.link import modes
from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import (
    MAX_OFFSET,
    CentroidRecord,
    Flavour,
    StateRecord,
    StatusFlags,
)

DESTINATION = [60.0, 0.0]


def navigating(rate: float = 10.0, **overrides: Any) -> Flight:
    """An agent at ENU (0, 0, 10) flocking with ``spaced`` toward :data:`DESTINATION`."""
    values = {"swarm.altitude": ALT, "agent.command_timeout": 0.05, "agent.command_retries": 0,
              "flock.strategy": "spaced", "flock.destination": DESTINATION,
              "spaced.consensus_rate": rate, "safety.enabled": False}
    values.update(overrides)
    config = load_config(None, values)
    link, bus = FakeLink(modes.ARDUPILOT, sysid=5), FakeBus()
    link.params["GUID_OPTIONS"] = 48.0
    agent = Agent(config, link, bus)  # type: ignore[arg-type]
    link.fly(agent.frame, (0.0, 0.0, ALT), modes.control_mode_name(modes.ARDUPILOT))
    flight = Flight(agent, link, bus, time.time())
    flight.until(AgentPhase.READY)
    bus.send("start")
    flight.step()
    assert agent.phase is AgentPhase.FLOCKING
    flight.first = len(link.setpoints)
    return flight


def neighbour(flight: Flight, sysid: int, pos: tuple[float, float, float],
              centroid: CentroidRecord | None) -> None:
    """A neighbour state measured now, with its centroid record (None: an older peer)."""
    rec = StateRecord(sysid, 1, flight.t, pos, (0.0, 0.0, 0.0), StatusFlags.AIRBORNE,
                      Flavour.PX4, "OFFBOARD")
    flight.bus.records[sysid] = Received(rec, flight.t, centroid)


@pytest.fixture
def flights() -> Iterator[list[Flight]]:
    made: list[Flight] = []
    yield made
    for flight in made:
        flight.agent.shutdown()


def test_older_peers_leave_the_agent_on_its_own_estimate(flights: list[Flight]) -> None:
    """Neighbours without records: the same setpoint as an agent without consensus (its
    own estimate with the goal tolerance), and no consensus offset."""
    with_consensus, without = navigating(10.0), navigating(0.0)
    flights += [with_consensus, without]
    for flight in flights:
        for sysid, pos in ((7, (12.0, 0.0, ALT)), (8, (0.0, 12.0, ALT))):
            neighbour(flight, sysid, pos, None)
        flight.fix((0.0, 0.0, ALT))
        flight.step()
    assert len(with_consensus.sent) == len(without.sent) == 1
    np.testing.assert_array_equal(with_consensus.sent[0], without.sent[0])
    assert with_consensus.agent.controller.degree == 0.0
    np.testing.assert_array_equal(with_consensus.agent.controller.offset, [0.0, 0.0])
    assert without.agent.controller.centroid_record() is None
    assert without.bus.centroids[-1] is None


def test_one_consensus_step_per_tick_and_the_record_published(flights: list[Flight]) -> None:
    flight = navigating()
    flights.append(flight)
    neighbour(flight, 7, (20.0, 0.0, ALT), CentroidRecord(1, (0.0, 0.0, 0.0), 1.0))
    neighbour(flight, 8, (0.0, 14.0, ALT), None)           # an older peer: not mixed
    flight.fix((0.0, 0.0, ALT))
    flight.step()
    controller = flight.agent.controller
    law = controller.law
    own = np.array([0.0, 0.0, 0.0, 0.0])
    others = np.array([[[20.0, 0.0, 0.0, 0.0], [0.0, 14.0, 0.0, 0.0]]])  # by sysid: 7, 8
    seen = sight_weights(law, own[None], others, np.array([[True, False]]))
    expected = consensus_step(law, own[None], others, seen, np.zeros((1, 2)),
                              np.zeros((1, 2, 2)), np.array([[1.0, -1.0]]), 0.05,
                              np.array([1.0]), controller.config.consensus_leak)[0]
    np.testing.assert_allclose(controller.offset, expected, atol=1e-6)
    assert controller.offset[0] > 0.0 and controller.degree == pytest.approx(1.0)
    command = horizontal_command(law, own, others[0], None, own[:2] + expected)
    np.testing.assert_allclose(flight.sent[0][:2], [command[1], command[0]], atol=1e-6)  # NED
    neighbour(flight, 7, (20.0, 0.0, ALT), CentroidRecord(1, (0.0, 0.0, 0.0), 1.0))
    flight.step()                                  # the next state carries (z_i, D_i)
    published, attached = flight.bus.published[-1], flight.bus.centroids[-1]
    assert attached is not None and attached.seq == published.seq
    np.testing.assert_allclose(attached.offset, [*expected, 0.0], atol=1e-6)
    assert attached.degree == pytest.approx(1.0)


def test_an_extreme_valid_record_gives_a_bounded_finite_setpoint(flights: list[Flight]) -> None:
    flight = navigating()
    flights.append(flight)
    neighbour(flight, 7, (20.0, 0.0, ALT), CentroidRecord(1, (MAX_OFFSET, 0.0, 0.0), 0.0))
    for _ in range(5):
        neighbour(flight, 7, (20.0, 0.0, ALT), CentroidRecord(1, (MAX_OFFSET, 0.0, 0.0), 0.0))
        flight.fix((0.0, 0.0, ALT))
        flight.step()
    limit = flight.agent.law.max_accel
    for setpoint in flight.sent:
        assert np.all(np.isfinite(setpoint)) and np.hypot(*setpoint[:2]) <= limit + 1e-9


def test_a_new_stretch_of_flocking_starts_from_the_own_position(flights: list[Flight]) -> None:
    flight = navigating()
    flights.append(flight)
    controller = flight.agent.controller

    def tick() -> None:
        neighbour(flight, 7, (20.0, 0.0, ALT), CentroidRecord(1, (0.0, 0.0, 0.0), 1.0))
        flight.fix((0.0, 0.0, ALT))
        flight.step()

    tick()
    first = controller.offset.copy()
    tick()
    tick()
    assert controller.offset[0] > first[0] > 0.0          # mixing on, from 0
    flight.bus.send("hold")
    tick()
    tick()
    assert flight.agent.phase is AgentPhase.HOLDING
    assert controller.centroid_record() is None and flight.bus.centroids[-1] is None
    flight.bus.send("start")
    tick()
    assert flight.agent.phase is AgentPhase.FLOCKING
    assert flight.bus.centroids[-1] is None        # published before this tick's step
    np.testing.assert_array_equal(controller.offset, [0.0, 0.0])  # no mixing yet
    tick()
    assert flight.bus.centroids[-1].offset == (0.0, 0.0, 0.0)     # z = 0 published first
    np.testing.assert_allclose(controller.offset, first, atol=1e-6)


def test_a_batch_with_agreed_estimates_equals_one_by_one(flights: list[Flight]) -> None:
    law = navigating().agent.law
    # a draw where agent 1's reference is not wholly its approach's, so that its agreed
    # centroid reaches its command (checked at the end)
    rng = np.random.default_rng(4)
    states = np.hstack([rng.uniform(-30.0, 30.0, (6, 2)), rng.normal(0.0, 1.0, (6, 2))])
    decisions = []
    for k in range(6):
        seen = [j for j in range(6) if j != k]
        pad = np.zeros(1)
        centroid = None if k == 0 else states[k, :2] + rng.normal(0.0, 5.0, 2)
        decisions.append(Decision(0.0, np.concatenate([states[k, :2], pad]),
                                  np.concatenate([states[k, 2:], pad]), states[k], law=law,
                                  neighbours=states[seen], centroid=centroid))
    sent: dict[int, np.ndarray] = {}
    batch = LawBatch()
    for k, decision in enumerate(decisions):
        batch.add(lambda d, c, k=k: sent.__setitem__(k, c), decision)
    batch.run()
    for k, decision in enumerate(decisions):
        alone = horizontal_command(law, decision.own, decision.neighbours, None,
                                   decision.centroid)
        np.testing.assert_allclose(sent[k], alone, rtol=1e-9, atol=1e-9)
    own_estimate = msgspec.structs.replace(decisions[1], centroid=None)
    assert not np.allclose(horizontal_command(law, own_estimate.own, own_estimate.neighbours),
                           sent[1])


@settings(deadline=None, max_examples=50)
@given(points=st.lists(st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0)),
                       min_size=2, max_size=12),
       seed=st.integers(0, 2**16))
def test_published_degrees_keep_the_sum_and_the_step_convex(points, seed) -> None:
    """Every agent weighing its own degree as the others hold it (a degree published at an
    earlier tick, at least this tick's) keeps the sum of the offsets, and every agent's
    step stays a convex combination (its estimate moves at most to its neighbours')."""
    rng = np.random.default_rng(seed)
    law = config_law(load_config(None, {"flock.strategy": "spaced",
                                        "flock.destination": DESTINATION}))
    states = np.hstack([np.array(points), np.zeros((len(points), 2))])
    n = states.shape[0]
    others = np.broadcast_to(states[None], (n, n, 4))
    seen = sight_weights(law, states, others, ~np.eye(n, dtype=bool))
    published = seen.sum(axis=1) + rng.uniform(0.0, 3.0, n)  # what each neighbour holds
    offsets = rng.normal(0.0, 10.0, (n, 2))
    stepped = consensus_step(law, states, others, seen, offsets,
                             np.broadcast_to(offsets[None], (n, n, 2)),
                             np.broadcast_to(published[None], (n, n)), 0.1, published)
    np.testing.assert_allclose(stepped.sum(axis=0), offsets.sum(axis=0), atol=1e-6)
    estimates, moved = states[:, :2] + offsets, states[:, :2] + stepped
    low, high = estimates.min(axis=0) - 1e-9, estimates.max(axis=0) + 1e-9
    assert np.all((moved >= low) & (moved <= high))


def test_the_leak_forgets_a_drifted_agreed_point() -> None:
    """A flock within sight whose estimates agree on a point 5 m off its centroid (what
    asynchronous mixing leaves) comes back to the centroid with ``agent.consensus_leak``,
    and stays off without it."""
    law = config_law(load_config(None, {"flock.strategy": "spaced",
                                        "flock.destination": DESTINATION}))
    leak = load_config(None, {}).agent.consensus_leak
    rng = np.random.default_rng(5)
    states = np.hstack([rng.uniform(-25.0, 25.0, (10, 2)), np.zeros((10, 2))])
    n = states.shape[0]
    others = np.broadcast_to(states[None], (n, n, 4))
    seen = sight_weights(law, states, others, ~np.eye(n, dtype=bool))
    centroid = states[:, :2].mean(axis=0)
    drifted = centroid + np.array([5.0, 0.0]) - states[:, :2]
    ends = []
    for rate in (leak, 0.0):
        offsets = drifted
        for _ in range(round(60.0 / 0.05)):  # 60 s of 20 Hz ticks
            offsets = consensus_step(law, states, others, seen, offsets,
                                     np.broadcast_to(offsets[None], (n, n, 2)),
                                     np.broadcast_to(seen.sum(axis=1)[None], (n, n)), 0.05,
                                     leak=rate)
        ends.append(states[:, :2] + offsets)
    with_leak, without = ends
    assert leak > 0.0
    assert np.abs(with_leak - centroid).max() < 0.5           # e^-3 of 5 m, and agreed
    assert np.abs(without - centroid - np.array([5.0, 0.0])).max() < 1e-9


@settings(deadline=None, max_examples=60)
@given(count=st.integers(0, 15), seed=st.integers(0, 2**16), dim=st.sampled_from([2, 3]),
       leak=st.sampled_from([0.0, 0.05, 1.0]), published=st.floats(0.0, 20.0))
def test_the_agents_step_is_the_swarms_step_of_one(count, seed, dim, leak, published) -> None:
    rng = np.random.default_rng(seed)
    law = config_law(load_config(None, {"flock.strategy": "spaced", "swarm.dim": dim,
                                        "flock.destination": [60.0, 0.0, 20.0][:dim]}))
    own = np.concatenate([rng.uniform(-50.0, 50.0, dim), rng.normal(0.0, 1.0, dim)])
    others = np.hstack([rng.uniform(-100.0, 100.0, (count, dim)),
                        rng.normal(0.0, 1.0, (count, dim))])
    valid = rng.random(count) < 0.7
    offset, others_offset = rng.normal(0.0, 10.0, dim), rng.normal(0.0, 10.0, (count, dim))
    others_degree = np.where(valid, rng.uniform(0.0, 20.0, count), -1.0)
    got, degree = agent_consensus_step(law, own, others, valid, offset, others_offset,
                                       others_degree, 0.05, published, leak)
    seen = sight_weights(law, own[None], others[None], valid[None])
    assert degree == pytest.approx(float(seen.sum()), abs=1e-12)
    if degree == 0.0:
        np.testing.assert_array_equal(got, offset)
        return
    want = consensus_step(law, own[None], others[None], seen, offset[None], others_offset[None],
                          others_degree[None], 0.05, np.array([max(published, degree)]),
                          leak)[0]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
