"""The host loop: each agent stepped at its own deadline, not at every wake-up."""

from __future__ import annotations

import logging
import threading
import time

from swarm_bridge.agent.host import run_agents
from swarm_bridge.agent.schedule import TickClock, spread_offset
from swarm_bridge.agent.stats import AgentStats

PERIOD = 0.05


class _Hosted:
    """An agent stand-in: a tick clock, counting its steps and those given a batch."""

    def __init__(self, index: int, ticks_to_finish: int = 0) -> None:
        self.period = PERIOD
        self.log = logging.LoggerAdapter(logging.getLogger("test"), {})
        self.stats = AgentStats()
        self.clock = TickClock(PERIOD, self.stats, spread_offset(index, PERIOD))
        self.ticks_to_finish = ticks_to_finish
        self.steps = 0
        self.batched = 0
        self.shut = False
        self.shutdown_timeout = 0.0

    @property
    def finished(self) -> bool:
        return 0 < self.ticks_to_finish <= self.stats.ticks

    @property
    def next_deadline(self) -> float:
        return self.clock.next_deadline(time.time())

    def step(self, now: float | None = None, batch: object = None) -> None:
        self.steps += 1
        if batch is not None:
            self.batched += 1
        self.clock.due(time.time() if now is None else now)


def _run(agents: list[_Hosted], seconds: float) -> None:
    stop = threading.Event()
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    try:
        run_agents(agents, stop)
    finally:
        stop.set()
        timer.cancel()


def test_each_agent_is_stepped_at_its_deadlines_with_a_batch() -> None:
    agents = [_Hosted(k) for k in range(5)]
    _run(agents, 1.0)
    for agent in agents:
        assert agent.stats.ticks > 0
        # once to start, then once per tick (or skipped deadline), not at every wake-up
        assert agent.steps <= agent.stats.ticks + agent.stats.missed_ticks + 2
        assert agent.batched == agent.steps - 1  # every step after the first one


def test_the_loop_returns_when_every_agent_has_finished() -> None:
    agents = [_Hosted(k, ticks_to_finish=3) for k in range(2)]
    start = time.monotonic()
    _run(agents, 30.0)
    assert time.monotonic() - start < 30.0
    assert all(a.finished for a in agents)
