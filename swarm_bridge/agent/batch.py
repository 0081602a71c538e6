"""The flock commands of several agents in one vectorised call.

A host steps the agents whose ticks fall due together with one :class:`LawBatch`: an agent
whose tick needs the flock law leaves its :class:`~swarm_bridge.agent.tick.Decision` in the
batch instead of computing it, and :meth:`LawBatch.run` computes the commands of all the
agents that share one law object (a worker's agents share theirs, and a ``goto`` gives
them one new law, :func:`~swarm_bridge.agent.control.law_with_goal`) and navigate by agreed
centroid estimates (a (M, f) ``centroid``) or each by its own, with one
:func:`~swarm_bridge.flock.law.flock_command` call, own states (M, 2f) among neighbours
padded to (M, Q, 2f) with invalid slots, the safety filter's QPs batched as it does them.
Then each agent sends its own. A batch of one is the standalone agent's.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from swarm_bridge.agent.tick import ControlTick, Decision
from swarm_bridge.flock.law import FlockLaw, flock_command
from swarm_bridge.flock.stale import SlotMargin

log = logging.getLogger("swarm_bridge.agent")

Sender = Callable[[Decision, np.ndarray | None], None]
"""Sends one agent's command (f,) m/s^2 ENU for its decision (None: the batched call
failed, the agent computes its own); never raises."""


def padded(decisions: list[Decision]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Own states (M, 2f), neighbour states (M, Q, 2f) and their validity (M, Q) of
    ``decisions`` for one call; an empty slot holds the agent's own state (as the diagonal
    of :func:`~swarm_bridge.flock.law.swarm_command`), marked invalid."""
    own = np.stack([d.own for d in decisions])
    counts = [0 if d.neighbours is None else len(d.neighbours) for d in decisions]
    slots = max(counts, default=0)
    others = np.repeat(own[:, None, :], slots, axis=1)
    valid = np.zeros((len(decisions), slots), dtype=bool)
    for k, (decision, count) in enumerate(zip(decisions, counts, strict=True)):
        if count:
            others[k, :count] = decision.neighbours
            valid[k, :count] = True
    return own, others, valid


def padded_margin(decisions: list[Decision], slots: int) -> SlotMargin | None:
    """The decisions' safety margins (M, Q) in the slots of :func:`padded` (0 in empty
    ones), or None if no decision has one (no filter, or ``agent.age_margin`` off)."""
    if all(d.margin is None for d in decisions):
        return None
    distance, speed = np.zeros((len(decisions), slots)), np.zeros((len(decisions), slots))
    for k, decision in enumerate(decisions):
        if decision.margin is not None:
            count = decision.margin.distance.shape[0]
            distance[k, :count] = decision.margin.distance
            speed[k, :count] = decision.margin.speed
    return SlotMargin(distance, speed)


class LawBatch:
    """Decisions waiting for the flock law, computed together by :meth:`run`."""

    def __init__(self) -> None:
        self._pending: list[tuple[Sender, Decision]] = []

    def add(self, send: Sender, decision: Decision) -> None:
        """Leave ``decision`` (its ``law`` set) to compute; ``send`` gets the command."""
        assert decision.law is not None and decision.neighbours is not None
        self._pending.append((send, decision))

    def run(self) -> None:
        """Compute every pending command, one call per law, and send each; never raises
        (after a failed batched call each agent computes its own, so an error is counted
        by the agent it belongs to)."""
        pending, self._pending = self._pending, []
        groups: dict[tuple[int, bool], list[tuple[Sender, Decision]]] = {}
        for item in pending:  # agreed centroid estimates or each agent's own: two calls
            groups.setdefault((id(item[1].law), item[1].centroid is None), []).append(item)
        for items in groups.values():
            law = items[0][1].law
            assert law is not None
            try:
                commands = _commands(law, [d for _, d in items])
            except Exception:
                log.exception("batched flock command of %d agents failed: one by one",
                              len(items))
                commands = None
            for k, (send, decision) in enumerate(items):
                send(decision, None if commands is None else commands[k])


def _commands(law: FlockLaw, decisions: list[Decision]) -> np.ndarray:
    if len(decisions) == 1:
        return ControlTick.command_of(decisions[0])[None, :]
    own, others, valid = padded(decisions)
    margin = padded_margin(decisions, others.shape[1])
    centroid = (None if decisions[0].centroid is None
                else np.stack([d.centroid for d in decisions]))  # type: ignore[misc]
    return np.asarray(flock_command(law, own, others, valid, margin, centroid), dtype=float)
