"""The loop that hosts agents in one process, and their shutdown.

:func:`run_agents` steps one or many agents at their control rate (a standalone agent,
or the agents of a SITL worker) from one selector loop: an agent is stepped when its
control tick is due (the flock commands of the agents due together computed in one
batched call, :mod:`.batch`), and in between its link is drained when its socket has something to
read (at most once per :data:`COALESCE` s, so a 50 Hz telemetry stream costs a few wake-ups
per tick, not one per message). Nothing is polled that has nothing to say: a worker of N
agents costs N steps per control period, not N per wake-up. :func:`shutdown_agents`
leaves all their vehicles safe at once: every exit request is sent first and the acks are
awaited together, so N vehicles take one exit timeout, not N.
"""

from __future__ import annotations

import heapq
import logging
import selectors
import threading
import time
from collections.abc import Sequence
from typing import Protocol

from swarm_bridge.agent.batch import LawBatch

log = logging.getLogger("swarm_bridge.agent")

COALESCE = 0.002
"""s: after a wake-up for readable sockets, the loop waits this long before the next one
(messages arriving meanwhile are handled together)."""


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

    def fileno(self) -> int | None: ...

    def step(self, now: float | None = None, batch: LawBatch | None = None) -> None: ...

    def poll_link(self) -> None: ...

    def begin_shutdown(self, why: str = ...) -> None: ...

    def shutdown_step(self) -> bool: ...

    def finish_shutdown(self) -> None: ...


def _selector(agents: Sequence[Hosted]) -> tuple[selectors.BaseSelector, list[Hosted]]:
    """A selector over the agents' link sockets, and the agents without one (stepped at
    every wake-up, as they cannot say when they have something to read)."""
    selector = selectors.DefaultSelector()
    blind: list[Hosted] = []
    for agent in agents:
        fd = agent.fileno()
        if fd is None:
            blind.append(agent)
            continue
        try:
            selector.register(fd, selectors.EVENT_READ, agent)
        except (ValueError, OSError, KeyError):  # not selectable, or a socket shared
            blind.append(agent)
    return selector, blind


def run_agents(agents: Sequence[Hosted], stop: threading.Event) -> None:
    """Step ``agents`` at their control rate until ``stop`` is set or all are finished.

    Each agent is stepped at its own deadline (a tick later than half a period is counted
    late by the agent); between deadlines the loop sleeps in the selector and drains the
    links whose sockets are readable. Does not shut the agents down: call
    :func:`shutdown_agents` afterwards.
    """
    if not agents:
        return
    period = min(a.period for a in agents)
    selector, blind = _selector(agents)
    for agent in agents:  # the first step starts each agent's clock
        agent.step()
    queue = [(a.next_deadline, k) for k, a in enumerate(agents)]
    heapq.heapify(queue)
    try:
        while not stop.is_set():
            now = time.time()
            batch = LawBatch()
            while queue and queue[0][0] <= now:
                _, k = heapq.heappop(queue)
                agents[k].step(batch=batch)  # its own clock: lateness as the agent sees it
                heapq.heappush(queue, (agents[k].next_deadline, k))
            for agent in blind:
                agent.step(batch=batch)
            batch.run()
            if all(a.finished for a in agents):
                return
            delay = min(queue[0][0] - time.time(), period)
            if delay <= 0.0:
                continue
            if selector.get_map():
                ready = selector.select(delay)
            else:
                stop.wait(delay)
                ready = []
            for key, _ in ready:
                key.data.poll_link()
            linger = min(COALESCE, queue[0][0] - time.time())
            if ready and linger > 0.0:
                stop.wait(linger)
    finally:
        selector.close()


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
