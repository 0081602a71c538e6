"""The loop that hosts agents in one process, and their shutdown.

:func:`run_agents` steps one or many agents at their control rate (a standalone agent,
or the agents of a SITL worker): each agent is stepped at its own deadline (a heap of
deadlines), and the flock commands of the agents due together are computed in one
batched call (:mod:`.batch`). Nothing is stepped that is not due: a worker of N agents
costs N steps (each draining its link) per control period, not N per wake-up.
:func:`shutdown_agents` leaves all their vehicles safe at once: every exit request is
sent first and the acks are awaited together, so N vehicles take one exit timeout, not N.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections.abc import Sequence
from typing import Protocol

from swarm_bridge.agent.batch import LawBatch

log = logging.getLogger("swarm_bridge.agent")


class Hosted(Protocol):
    """What the host loop needs of an agent (:class:`~swarm_bridge.agent.Agent`)."""

    period: float
    log: logging.LoggerAdapter

    @property
    def finished(self) -> bool: ...

    @property
    def next_deadline(self) -> float: ...

    @property
    def shut(self) -> bool: ...

    @property
    def shutdown_timeout(self) -> float: ...

    def step(self, now: float | None = None, batch: LawBatch | None = None) -> None: ...

    def begin_shutdown(self, why: str = ...) -> None: ...

    def shutdown_step(self) -> bool: ...

    def finish_shutdown(self) -> None: ...


def run_agents(agents: Sequence[Hosted], stop: threading.Event) -> None:
    """Step ``agents`` at their control rate until ``stop`` is set or all are finished.

    Each agent is stepped at its own deadline (a tick later than half a period is counted
    late by the agent), the agents due together sharing one :class:`LawBatch`; the loop
    sleeps to the next deadline (never longer than one period). Does not shut the agents
    down: call :func:`shutdown_agents` afterwards.
    """
    if not agents:
        return
    period = min(a.period for a in agents)
    for agent in agents:  # the first step starts each agent's clock
        agent.step()
    queue = [(a.next_deadline, k) for k, a in enumerate(agents)]
    heapq.heapify(queue)
    while not stop.is_set():
        now = time.time()
        batch = LawBatch()
        while queue and queue[0][0] <= now:
            _, k = heapq.heappop(queue)
            agents[k].step(batch=batch)  # its own clock reading: lateness as the agent sees it
            heapq.heappush(queue, (agents[k].next_deadline, k))
        batch.run()
        if all(a.finished for a in agents):
            return
        delay = min(queue[0][0] - time.time(), period)
        if delay > 0.0:
            stop.wait(delay)


def shutdown_agents(agents: Sequence[Hosted], timeout: float | None = None) -> None:
    """Shut several agents down together; never raises.

    Every agent first asks its vehicle for its exit mode, then all acks are awaited in
    one loop, for at most ``timeout`` s (default: the longest agent's
    ``shutdown_timeout`` + 0.5 s); then each agent reports and closes.
    """
    live = [a for a in agents if not a.shut]
    for agent in live:
        try:
            agent.begin_shutdown()
            agent.shutdown_step()
        except Exception:
            agent.log.exception("beginning shutdown")
    if timeout is None:
        timeout = max((a.shutdown_timeout for a in live), default=0.0) + 0.5
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        waiting = False
        for agent in live:
            try:
                waiting |= agent.shutdown_step()
            except Exception:
                agent.log.exception("during shutdown")
        if not waiting:
            break
        time.sleep(0.01)
    for agent in live:
        try:
            agent.finish_shutdown()
        except Exception:
            agent.log.exception("finishing shutdown")
