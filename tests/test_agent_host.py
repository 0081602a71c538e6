"""The host loop: agents stepped at their deadlines, links drained only when readable."""

from __future__ import annotations

import logging
import socket
import threading
import time

from swarm_bridge.agent.host import run_agents
from swarm_bridge.agent.schedule import TickClock, spread_offset
from swarm_bridge.agent.stats import AgentStats

PERIOD = 0.05


class _Hosted:
    """An agent stand-in: a tick clock and a UDP socket (or none), counting calls."""

    def __init__(self, index: int, selectable: bool = True, ticks_to_finish: int = 0) -> None:
        self.period = PERIOD
        self.log = logging.LoggerAdapter(logging.getLogger("test"), {})
        self.stats = AgentStats()
        self.clock = TickClock(PERIOD, self.stats, spread_offset(index, PERIOD))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.selectable = selectable
        self.ticks_to_finish = ticks_to_finish
        self.steps = 0
        self.polls = 0
        self.received = 0
        self.shut = False
        self.shutdown_timeout = 0.0

    @property
    def finished(self) -> bool:
        return 0 < self.ticks_to_finish <= self.stats.ticks

    @property
    def next_deadline(self) -> float:
        return self.clock.next_deadline(time.time())

    def fileno(self) -> int | None:
        return self.sock.fileno() if self.selectable else None

    def step(self, now: float | None = None, batch: object = None) -> None:
        self.steps += 1
        self._drain()
        self.clock.due(time.time() if now is None else now)

    def poll_link(self) -> None:
        self.polls += 1
        self._drain()

    def _drain(self) -> None:
        try:
            while True:
                self.sock.recv(64)
                self.received += 1
        except BlockingIOError:
            pass

    def close(self) -> None:
        self.sock.close()


def _run(agents: list[_Hosted], seconds: float, feed: _Hosted | None = None) -> None:
    stop = threading.Event()
    sent = threading.Event()

    def send() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.is_set():
                if feed is not None:
                    tx.sendto(b"x" * 40, feed.sock.getsockname())
                    sent.set()
                time.sleep(0.005)

    sender = threading.Thread(target=send)
    sender.start()
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    try:
        run_agents(agents, stop)
    finally:
        stop.set()
        timer.cancel()
        sender.join()
        for agent in agents:
            agent.close()


def test_only_the_readable_link_is_drained_between_ticks() -> None:
    agents = [_Hosted(k) for k in range(3)]
    _run(agents, 1.0, feed=agents[0])
    assert all(a.stats.ticks > 0 for a in agents)
    assert agents[0].polls > 0 and agents[0].received > 0
    assert agents[1].polls == 0 and agents[2].polls == 0
    # every agent is stepped once per tick (and once to start), not at every wake-up
    for agent in agents[1:]:
        assert agent.steps <= agent.stats.ticks + agent.stats.missed_ticks + 2


def test_an_agent_without_a_descriptor_is_stepped_at_every_wake_up() -> None:
    blind = _Hosted(0, selectable=False)
    other = _Hosted(1)
    _run([blind, other], 0.6)
    assert blind.stats.ticks > 0 and other.stats.ticks > 0
    assert blind.steps > other.steps


def test_the_loop_returns_when_every_agent_has_finished() -> None:
    agents = [_Hosted(k, ticks_to_finish=3) for k in range(2)]
    start = time.monotonic()
    _run(agents, 30.0)
    assert time.monotonic() - start < 30.0
    assert all(a.finished for a in agents)
