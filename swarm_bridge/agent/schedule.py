"""When the agent's control ticks are due: a fixed period, lateness and missed ticks counted."""

from __future__ import annotations

import math

from swarm_bridge.agent.stats import AgentStats


def group_phase(group: int, groups: int, host: int, hosts: int, period: float) -> float:
    """Tick phase (s) of tick group ``group`` of the ``groups`` of host process ``host``
    of ``hosts``: a process's groups evenly spaced over the period, and the processes'
    groups shifted against each other by a ``hosts``-th of a spacing, so that the groups
    of all the processes on a machine take their turns instead of falling due together,
    and each group's states (published once all its agents stepped) reach the next
    group before its read."""
    return (group + (host % hosts) / hosts) / groups * period


class TickClock:
    """Deadlines every ``period`` s (UNIX time). Without a ``phase`` the first one is the
    first look; with one, deadlines are the UNIX times ``k period + phase`` (s), the first
    one at or after the first look, so that clocks of one phase fall due at the same
    instant whenever they were started, in one process or in several.

    A tick later than half a period counts as late; deadlines skipped entirely count as
    missed (and are not caught up). A clock that steps back restarts the deadlines.
    """

    def __init__(self, period: float, stats: AgentStats, phase: float | None = None) -> None:
        self.period = period
        self.phase = phase
        self._stats = stats
        self._next: float | None = None
        self.lateness = 0.0
        """s: how late the last tick due was after its deadline (the first one missed)."""

    def next_deadline(self, now: float) -> float:
        """UNIX time (s) of the next tick (``now`` before the first look)."""
        return now if self._next is None else self._next

    def _start(self, now: float) -> float:
        """The first deadline for a first look (or a restart) at ``now``."""
        phase, period = self.phase, self.period
        if phase is None:
            return now
        # the same float for every clock of the phase: an integer multiple plus the phase
        return math.ceil((now - phase) / period) * period + phase

    def due(self, now: float) -> bool:
        """Whether a tick is due at ``now``; when it is, count it and move the deadline on."""
        if self._next is None or self._next - now > 2.0 * self.period:
            self._next = self._start(now)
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
        if self.phase is not None:  # on the grid again, to the bit
            self._next = round((self._next - self.phase) / self.period) * self.period \
                + self.phase
        return True
