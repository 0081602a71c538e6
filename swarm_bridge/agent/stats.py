"""Counters and timing samples of one agent."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_SAMPLES = 200_000


class Samples:
    """The last ``size`` float samples, in a numpy ring: a tick adds its neighbours' 150
    ages (N = 200) with one copy, where a deque took a Python float object for each.

    Sized and iterable, oldest first; :meth:`array` gives them as one array.
    """

    def __init__(self, size: int = _SAMPLES) -> None:
        self._data = np.empty(size)
        self._end = 0  # where the next sample goes
        self._count = 0

    def append(self, value: float) -> None:
        """Add one sample (the oldest is forgotten once ``size`` are held)."""
        self._data[self._end] = value
        self._end = (self._end + 1) % self._data.size
        self._count = min(self._count + 1, self._data.size)

    def extend(self, values: np.ndarray) -> None:
        """Add the samples ``values`` (1-D), in order."""
        values = np.asarray(values, dtype=float).reshape(-1)
        size, k = self._data.size, values.shape[0]
        if self._end + k < size:  # the common case: one copy
            self._data[self._end:self._end + k] = values
            self._end += k
            self._count = min(self._count + k, size)
            return
        values = values[-size:]
        k = values.shape[0]
        first = min(k, size - self._end)
        self._data[self._end:self._end + first] = values[:first]
        self._data[:k - first] = values[first:]
        self._end = (self._end + k) % size
        self._count = min(self._count + k, size)

    def array(self) -> np.ndarray:
        """The samples held, oldest first (a copy)."""
        if self._count < self._data.size:
            return self._data[:self._count].copy()
        return np.concatenate((self._data[self._end:], self._data[:self._end]))

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[float]:
        return iter(self.array().tolist())


@dataclass
class AgentStats:
    """Counters and samples of one agent.

    ``lateness`` holds each tick's delay after its deadline (s); ``neighbour_ages`` the
    age (s) of every neighbour state used at decision time. Both keep the last 200,000
    (:class:`Samples`).
    """

    ticks: int = 0
    late_ticks: int = 0
    missed_ticks: int = 0
    lateness: Samples = field(default_factory=Samples)
    neighbour_ages: Samples = field(default_factory=Samples)
    setpoints_sent: int = 0
    setpoints_skipped: int = 0
    neighbours_dropped: int = 0
    published: int = 0
    stale_own: int = 0
    impostor_states: int = 0
    """States on this agent's own key that it did not publish (a duplicate sysid)."""
    brakes: int = 0
    """Brakes begun, whatever the cause (:class:`~swarm_bridge.agent.tick.BrakeCause`)."""
    brake_causes: dict[str, int] = field(default_factory=dict)
    """Brakes begun, by cause (``stale-neighbours``, ``stale-own-fix``, ``late-tick``,
    ``old-neighbour``)."""
    brake_setpoints: int = 0
    """Zero-velocity setpoints sent to brake through the autopilot's own loop."""
    commands: int = 0
    errors: int = 0

    def count_brake(self, cause: str) -> None:
        """Count a brake that begins for ``cause``."""
        self.brakes += 1
        self.brake_causes[cause] = self.brake_causes.get(cause, 0) + 1

    def percentile(self, name: str, q: float) -> float | None:
        """The q-th percentile (0..100) of ``lateness`` or ``neighbour_ages`` (None if empty)."""
        data = getattr(self, name)
        return float(np.percentile(data.array(), q)) if data else None

    def summary(self) -> dict[str, Any]:
        """Counters and p50/p99 of the samples, JSON-ready."""
        return {
            "ticks": self.ticks, "late_ticks": self.late_ticks,
            "missed_ticks": self.missed_ticks,
            "on_time": (1.0 - self.late_ticks / self.ticks) if self.ticks else None,
            "lateness_p50": self.percentile("lateness", 50),
            "lateness_p99": self.percentile("lateness", 99),
            "age_p50": self.percentile("neighbour_ages", 50),
            "age_p99": self.percentile("neighbour_ages", 99),
            "setpoints_sent": self.setpoints_sent, "setpoints_skipped": self.setpoints_skipped,
            "neighbours_dropped": self.neighbours_dropped, "published": self.published,
            "stale_own": self.stale_own, "impostor_states": self.impostor_states,
            "brakes": self.brakes, "brake_causes": dict(self.brake_causes),
            "brake_setpoints": self.brake_setpoints, "commands": self.commands,
            "errors": self.errors,
        }
