"""When the agent's control ticks are due: a fixed period, lateness and missed ticks counted."""

from __future__ import annotations

from swarm_bridge.agent.stats import AgentStats

GOLDEN = 0.6180339887498949


def spread_offset(index: int, period: float) -> float:
    """First-tick offset (s) of the ``index``-th agent hosted in one process: the golden
    ratio spreads the hosted agents' ticks over the period instead of a burst."""
    return (index * GOLDEN) % 1.0 * period


class TickClock:
    """Deadlines every ``period`` s (UNIX time), the first ``offset`` s after the first look.

    A tick later than half a period counts as late; deadlines skipped entirely count as
    missed (and are not caught up). A clock that steps back restarts the deadlines.
    """

    def __init__(self, period: float, stats: AgentStats, offset: float = 0.0) -> None:
        self.period = period
        self.offset = offset
        self._stats = stats
        self._next: float | None = None
        self.lateness = 0.0
        """s: how late the last tick due was after its deadline (the first one missed)."""

    def next_deadline(self, now: float) -> float:
        """UNIX time (s) of the next tick (``now`` before the first look)."""
        return now if self._next is None else self._next

    def due(self, now: float) -> bool:
        """Whether a tick is due at ``now``; when it is, count it and move the deadline on."""
        if self._next is None:
            self._next = now + self.offset
        if self._next - now > 2.0 * self.period:
            self._next = now
        if now < self._next:
            return False
        stats = self._stats
        lateness = self.lateness = now - self._next
        stats.ticks += 1
        stats.lateness.append(lateness)
        if lateness > 0.5 * self.period:
            stats.late_ticks += 1
        self._next += self.period
        if now >= self._next:
            missed = int((now - self._next) // self.period) + 1
            stats.missed_ticks += missed
            self._next += missed * self.period
        return True
