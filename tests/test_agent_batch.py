"""Batched flock commands, filtered hold commands and state publications: the same as
agent by agent."""

from __future__ import annotations

import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
from fake_bus import FakeBus
from fake_link import FakeLink

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.batch import LawBatch
from swarm_bridge.agent.control import hold_command, hold_nominal, horizontal_command, law_with_goal
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.tick import Decision
from swarm_bridge.config import load_config
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.flock.stale import age_margin

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _law(name: str, dim: int = 2) -> FlockLaw:
    config = load_config(CONFIGS / name, {"swarm.dim": dim} if dim == 3 else None)
    return FlockLaw.from_sections(config.flock, dim, safety=config.safety,
                                  olfati_saber=config.olfati_saber, spaced=config.spaced,
                                  obstacles=config.obstacles)


def _decisions(law: FlockLaw, rng: np.random.Generator, count: int) -> list[Decision]:
    """Agents of one flock in a 60 m square, each seeing a different number of the others."""
    f = law.dim
    states = np.hstack([rng.uniform(-30.0, 30.0, (count, f)), rng.normal(0.0, 1.0, (count, f))])
    out = []
    for k in range(count):
        seen = [j for j in range(count) if j != k and rng.random() < 0.7]
        pad = np.zeros(3 - f)
        out.append(Decision(0.0, np.concatenate([states[k, :f], pad]),
                            np.concatenate([states[k, f:], pad]), states[k], law=law,
                            neighbours=states[seen].reshape(-1, 2 * f)))
    return out


def _batched(decisions: list[Decision]) -> dict[int, np.ndarray]:
    """The command each of ``decisions`` gets from one batch, by index."""
    sent: dict[int, np.ndarray] = {}
    batch = LawBatch()
    for k, decision in enumerate(decisions):
        batch.add(lambda d, c, k=k: sent.__setitem__(k, c), decision)
    batch.run()
    return sent


# A 3-D agent near a constraint has its safety QP solved by Clarabel (no planar exact
# path), in one block-diagonal problem in the batch and alone otherwise: the two optima
# agree to the interior-point solver's accuracy (2e-8 m/s^2 in this draw), not to rounding
# (with the filter off the commands agree to 1e-15).
@pytest.mark.parametrize(("config", "dim", "tolerance"),
                         [("spaced.toml", 2, 1e-9), ("aggregation.toml", 2, 1e-9),
                          ("spaced.toml", 3, 1e-6)])
def test_a_batch_gives_every_agent_its_own_command(config: str, dim: int,
                                                   tolerance: float) -> None:
    law = _law(config, dim)
    decisions = _decisions(law, np.random.default_rng(7), 12)
    sent = _batched(decisions)
    for k, decision in enumerate(decisions):
        alone = horizontal_command(law, decision.own, decision.neighbours)
        np.testing.assert_allclose(sent[k], alone, rtol=tolerance, atol=tolerance)


def test_a_batch_keeps_each_agents_own_age_margins() -> None:
    law = _law("spaced.toml")
    rng = np.random.default_rng(11)
    decisions = []
    for k, decision in enumerate(_decisions(law, rng, 10)):
        assert decision.neighbours is not None
        q = len(decision.neighbours)
        margin = age_margin(rng.uniform(0.0, 1.0, q), rng.uniform(0.0, 5.0, q), 0.05, 1.0,
                            5.0, 0.5)
        decisions.append(msgspec.structs.replace(decision, margin=margin if k % 3 else None))
    sent = _batched(decisions)
    for k, decision in enumerate(decisions):
        alone = horizontal_command(law, decision.own, decision.neighbours, decision.margin)
        np.testing.assert_allclose(sent[k], alone, rtol=1e-5, atol=1e-5)  # QP tolerance
    exact = [horizontal_command(law, d.own, d.neighbours) for d in decisions]
    assert any(not np.allclose(sent[k], exact[k]) for k in range(len(decisions)))


def test_agents_with_other_laws_are_computed_apart_and_a_failure_is_theirs() -> None:
    law = _law("spaced.toml")
    rng = np.random.default_rng(3)
    moved = law_with_goal(law, np.array([100.0, 0.0]))
    assert law_with_goal(law, np.array([100.0, 0.0])) is moved  # one goto, one shared law
    decisions = _decisions(law, rng, 4) + _decisions(moved, rng, 3)
    broken = Decision(0.0, np.zeros(3), np.zeros(3), np.zeros(3), law=moved,  # (2f,) is 4
                      neighbours=np.zeros((1, 4)))
    got: list[tuple[Decision, np.ndarray | None]] = []
    batch = LawBatch()
    for decision in [*decisions, broken]:
        batch.add(lambda d, c: got.append((d, c)), decision)
    batch.run()
    assert len(got) == 8
    for decision, command in got:
        if decision.law is law:
            np.testing.assert_allclose(command, horizontal_command(law, decision.own,
                                                                   decision.neighbours),
                                       rtol=1e-9, atol=1e-9)
        else:
            assert command is None  # the moved group's call failed: each computes its own


def test_hold_commands_are_filtered_in_one_batch_each_as_alone() -> None:
    law = _law("spaced.toml")
    assert law.safety is not None
    rng = np.random.default_rng(5)
    decisions, holds = [], []
    for k, decision in enumerate(_decisions(law, rng, 10)):
        assert decision.neighbours is not None
        hold_law = law_with_goal(law, decision.own[:2] + rng.uniform(-5.0, 5.0, 2))
        holds.append(hold_law)
        decisions.append(msgspec.structs.replace(
            decision, law=None, command=hold_nominal(hold_law, decision.own),
            safety=hold_law.safety, neighbours=decision.neighbours[: 3 * k]))  # 0: none
    sent = _batched(decisions)
    for k, decision in enumerate(decisions):
        alone = hold_command(holds[k], decision.own, decision.neighbours)
        np.testing.assert_allclose(sent[k], alone, rtol=1e-5, atol=1e-5)  # QP tolerance
    unfiltered = [d.command for d in decisions]
    assert any(not np.allclose(sent[k], unfiltered[k]) for k in range(len(decisions)))


def test_publications_go_out_when_the_batch_runs_before_the_commands() -> None:
    law = _law("spaced.toml")
    order: list[str] = []
    batch = LawBatch()
    for k, decision in enumerate(_decisions(law, np.random.default_rng(2), 3)):
        batch.publish(lambda k=k: order.append(f"put {k}"))
        batch.add(lambda d, c, k=k: order.append(f"send {k}"), decision)
    assert not order
    batch.run()
    assert order == ["put 0", "put 1", "put 2", "send 0", "send 1", "send 2"]
    batch.run()
    assert len(order) == 6  # each once


def test_a_tick_groups_agents_decide_on_each_others_states_of_this_tick() -> None:
    config = load_config(CONFIGS / "spaced.toml", {"swarm.n": 3, "agent.start": "immediately"})
    bus = FakeBus(echo=True)  # a session's own puts reach its own subscription at once
    links = [FakeLink(sysid=k + 1) for k in range(3)]
    agents = [Agent(config, link, bus) for link in links]  # type: ignore[arg-type]
    t = time.time()
    for k, (agent, link) in enumerate(zip(agents, links, strict=True)):
        link.params["GUID_OPTIONS"] = 48.0
        link.fly(agent.frame, (12.0 * k, 0.0, config.swarm.altitude), "GUIDED")
    for _ in range(60):  # the agents of one group, stepped together as a host steps them
        t += 0.05
        batch = LawBatch()
        for agent, link in zip(agents, links, strict=True):
            link.fix_time = t - 0.01  # a new fix each period
            link.fix_received = time.monotonic()
            agent.step(t, batch)
        batch.run()
    assert all(a.phase is AgentPhase.FLOCKING for a in agents)
    for agent in agents:
        neighbours = agent.neighbours
        assert neighbours is not None and len(neighbours) == 2
        # this tick's states of the other two (fixes 10 ms old), not the last tick's
        np.testing.assert_allclose(neighbours.ages, [0.01, 0.01], atol=1e-6)
