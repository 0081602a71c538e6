"""Duplicate-sysid detection: a state on an agent's own key that it did not publish."""

from __future__ import annotations

from collections import deque

from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import StateRecord


class ImpostorWatch:
    """Remembers the agent's last ``remember`` states (seq, time) it published; a state on
    its own key that is none of them comes from another agent flying under its sysid."""

    def __init__(self, remember: int = 64) -> None:
        self._remember = remember
        self._order: deque[tuple[int, float]] = deque()
        self._published: set[tuple[int, float]] = set()

    def published(self, record: StateRecord) -> None:
        """Note a state this agent put on the bus (the oldest noted one forgotten)."""
        key = (record.seq, record.time)
        if key in self._published:
            return
        self._order.append(key)
        self._published.add(key)
        if len(self._order) > self._remember:
            self._published.discard(self._order.popleft())

    def foreign(self, got: Received | None) -> bool:
        """Whether ``got`` (the bus's latest state on the agent's key) is someone else's."""
        return got is not None and (got.record.seq, got.record.time) not in self._published
