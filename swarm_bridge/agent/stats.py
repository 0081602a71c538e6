"""Counters and timing samples of one agent."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_SAMPLES = 200_000


@dataclass
class AgentStats:
    """Counters and samples of one agent.

    ``lateness`` holds each tick's delay after its deadline (s); ``neighbour_ages`` the
    age (s) of every neighbour state used at decision time. Both keep the last 200,000.
    """

    ticks: int = 0
    late_ticks: int = 0
    missed_ticks: int = 0
    lateness: deque[float] = field(default_factory=lambda: deque(maxlen=_SAMPLES))
    neighbour_ages: deque[float] = field(default_factory=lambda: deque(maxlen=_SAMPLES))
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
        return float(np.percentile(np.fromiter(data, float), q)) if data else None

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
