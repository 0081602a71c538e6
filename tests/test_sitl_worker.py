"""The SITL worker's shutdown: every hosted vehicle is left safe within the grace period the
orchestrator gives a worker before SIGKILL, the exit requests of all agents together."""

from __future__ import annotations

import gc
import threading
import time
from collections import deque
from typing import Any

import numpy as np
import pytest
from fake_bus import FakeBus
from fake_link import FakeLink
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.config import load_config
from swarm_bridge.sitl import worker

N = 6


def hosted_agents(**overrides: Any) -> tuple[list[Agent], list[FakeLink]]:
    """N agents that took over vehicles already flying in GUIDED, READY."""
    values = {"swarm.altitude": 10.0, "agent.command_timeout": 0.3, "agent.command_retries": 0}
    values.update(overrides)
    config = load_config(None, values)
    bus = FakeBus()
    links = [FakeLink(sysid=k + 1) for k in range(N)]
    agents = [Agent(config, link, bus) for link in links]  # type: ignore[arg-type]
    for k, (agent, link) in enumerate(zip(agents, links, strict=True)):
        link.params["GUID_OPTIONS"] = 48.0
        link.fly(agent.frame, (5.0 * k, 0.0, 10.0), "GUIDED")
    t = time.time()
    for _ in range(100):
        t += 0.05
        for agent in agents:
            agent.step(t)
    assert all(a.phase is AgentPhase.READY for a in agents), [a.status() for a in agents]
    return agents, links


def test_every_hosted_vehicle_is_left_safe_not_one_after_the_other() -> None:
    agents, links = hosted_agents()

    def after_all_asked(pending: Any) -> int | None:
        """Ack an exit mode only once every vehicle was asked for one: an agent that waits
        for its own ack before the next one asks never gets it."""
        if pending.command == mavlink.MAV_CMD_DO_SET_MODE \
                and not all(link.modes_asked() for link in links):
            return None
        return mavlink.MAV_RESULT_ACCEPTED

    for link in links:
        link.answer = after_all_asked
    worker.leave_safe(agents)
    assert [link.mode for link in links] == ["BRAKE"] * N
    assert all(a.shut and link.closed for a, link in zip(agents, links, strict=True))


def test_the_shutdown_fits_in_the_grace_period(monkeypatch: Any) -> None:
    agents = [Agent(load_config(None, {"agent.command_timeout": 5.0,  # type: ignore[arg-type]
                                       "agent.command_retries": 3}), FakeLink(), FakeBus())]
    budgets: list[float] = []
    monkeypatch.setattr(worker, "shutdown_agents",
                        lambda hosted, timeout: budgets.append(timeout))
    worker.leave_safe(agents)
    assert agents[0].shutdown_timeout > worker.WORKER_GRACE  # 20 s of exit requests asked for
    assert budgets == [worker.WORKER_GRACE - worker.CLOSING]


def test_the_final_statistics_keep_an_even_share_of_a_long_runs_samples() -> None:
    # 25 agents' worth of full sample buffers (200,000 each) from a long run
    rng = np.random.default_rng(1)
    full = [deque(rng.exponential(0.01, 200_000).tolist(), maxlen=200_000) for _ in range(25)]
    kept = worker.thinned(full, worker.STATS_SAMPLES)
    assert 0.9 * worker.STATS_SAMPLES <= len(kept) <= worker.STATS_SAMPLES
    everything = np.concatenate([np.asarray(d) for d in full])
    assert kept[0] == everything[0]
    for q in (50, 99):
        assert np.percentile(kept, q) == pytest.approx(np.percentile(everything, q), rel=0.05)
    short = [deque([0.1, 0.2]), deque([0.3])]
    assert worker.thinned(short, worker.STATS_SAMPLES) == [0.1, 0.2, 0.3]
    assert worker.thinned([], worker.STATS_SAMPLES) == []


@pytest.mark.parametrize("count", [1, 5, worker.BATCH, worker.BATCH + 1, 100, 125, 255])
def test_a_workers_agents_tick_in_groups_as_even_as_can_be(count: int) -> None:
    sizes = np.bincount([worker.group_of(k, count) for k in range(count)])
    assert sizes.size == -(-count // worker.BATCH)  # as few groups as BATCH allows
    assert sizes.max() <= worker.BATCH and sizes.max() - sizes.min() <= sizes.size
    assert list(sizes) == sorted(sizes, reverse=True)  # consecutive agents, in order


@pytest.mark.parametrize("count", [5, 100, 125])
@pytest.mark.parametrize("workers", [2, 3])
def test_a_workers_groups_are_evenly_spaced_and_the_workers_take_turns(
        count: int, workers: int) -> None:
    period = 0.05
    groups = worker.group_count(count)
    every = []
    for index in range(workers):
        phases = {worker.tick_phase(k, count, index, workers, period) for k in range(count)}
        assert len(phases) == groups  # one phase per group
        assert all(0.0 <= p < period for p in phases)
        every += phases
    # all the workers' groups together: evenly spaced over the period
    gaps = np.diff([*sorted(every), min(every) + period])
    assert gaps == pytest.approx(np.full(groups * workers, period / groups / workers))


def test_the_start_up_objects_are_left_out_of_later_collections() -> None:
    agents, links = hosted_agents()
    try:
        worker.freeze_start_up()
        assert gc.get_freeze_count() > 0
        collected = {id(o) for o in gc.get_objects()}  # what later collections traverse
        assert not collected & {id(agents[0]), id(agents[0].stats), id(links[0])}
    finally:
        gc.unfreeze()


def test_a_signal_that_interrupts_the_stop_being_set_does_not_hang_the_worker() -> None:
    stop = threading.Event()
    handler = worker.StopSignal(stop)
    # as a signal arriving while the main thread is inside stop.set(), holding its lock
    with stop._cond:  # type: ignore[attr-defined]
        handler()  # returns at once instead of waiting for the lock held here
        handler()
        assert not stop.is_set()
    assert stop.wait(5.0)  # set as soon as the lock is free
    first = handler.at
    assert first is not None
    handler()
    assert handler.at == first  # the first signal's time
