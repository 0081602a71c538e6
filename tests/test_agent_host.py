"""The host loop: each agent stepped at its own deadline, not at every wake-up, and once
(not once per missed deadline) after the process stalled."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from swarm_bridge.agent.host import run_agents
from swarm_bridge.agent.schedule import TickClock, group_phase
from swarm_bridge.agent.stats import AgentStats

PERIOD = 0.05


class _Hosted:
    """An agent stand-in: a tick clock, counting its steps and those given a batch."""

    def __init__(self, index: int, ticks_to_finish: int = 0) -> None:
        self.period = PERIOD
        self.log = logging.LoggerAdapter(logging.getLogger("test"), {})
        self.stats = AgentStats()
        self.clock = TickClock(PERIOD, self.stats, group_phase(index, 5, 0, 1, PERIOD))
        self.ticks_to_finish = ticks_to_finish
        self.steps = 0
        self.batched = 0
        self.late: list[float] = []
        """s: the lateness of each tick more than 1 s late."""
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
        if self.clock.due(time.time() if now is None else now) and self.clock.lateness > 1.0:
            self.late.append(self.clock.lateness)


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


def test_after_a_stall_each_agent_ticks_once_not_once_per_missed_deadline(
        monkeypatch: pytest.MonkeyPatch) -> None:
    real = time.time
    stall = [0.0]  # s the process "stopped" for: the wall clock jumps by it
    monkeypatch.setattr(time, "time", lambda: real() + stall[0])
    agents = [_Hosted(k) for k in range(4)]
    first = agents[0]
    step = first.step

    def stalling_step(now: float | None = None, batch: object = None) -> None:
        step(now, batch)
        if first.stats.ticks == 5:
            stall[0] = 3.0  # 60 periods pass before the loop looks at the clock again

    first.step = stalling_step  # type: ignore[method-assign]
    _run(agents, 1.5)
    assert stall[0] == 3.0
    for agent in agents:
        # the stall is one late tick (the agent brakes there), the missed deadlines are
        # counted, not caught up with a burst of ticks
        assert len(agent.late) == 1 and agent.late[0] > 2.0
        assert agent.stats.missed_ticks >= 50


def test_clocks_of_one_phase_fall_due_together_whenever_they_started() -> None:
    start = 1.8e9 + 0.0123  # s, UNIX
    phase = 0.02
    clocks = [TickClock(PERIOD, AgentStats(), phase) for _ in range(5)]
    for k, clock in enumerate(clocks):  # first looks spread over more than a period
        clock.due(start + 0.013 * k)
    deadlines = {clock.next_deadline(0.0) for clock in clocks}
    assert len(deadlines) <= 2  # one instant, or that and the next one
    first = min(deadlines)
    assert first >= start and (first - phase) / PERIOD == pytest.approx(
        round((first - phase) / PERIOD), abs=1e-6)  # on the phase's grid
    t = max(deadlines)
    for _ in range(200):  # and they stay together, to the bit, late ticks and all
        t += PERIOD * (1.7 if _ % 7 == 0 else 1.0)
        for clock in clocks:
            clock.due(t)
        assert len({clock.next_deadline(0.0) for clock in clocks}) == 1


def test_a_clock_without_a_phase_ticks_at_its_first_look() -> None:
    clock = TickClock(PERIOD, AgentStats())
    assert clock.due(1.8e9 + 0.0123)
    assert clock.next_deadline(0.0) == pytest.approx(1.8e9 + 0.0123 + PERIOD)
