"""The flock commands of several agents in one vectorised call.

A host steps the agents whose ticks fall due together with one :class:`LawBatch`: an agent
whose tick needs the flock law leaves its :class:`~swarm_bridge.agent.tick.Decision` in the
batch instead of computing it, and :meth:`LawBatch.run` computes the commands of all the
agents that share one law object (a worker's agents share theirs, and a ``goto`` gives
them one new law, :func:`~swarm_bridge.agent.control.law_with_goal`) and navigate by agreed
centroid estimates (a (M, f) ``centroid``) or each by its own, with one
:func:`~swarm_bridge.flock.law.flock_command` call, own states (M, 2f) among neighbours
padded to (M, Q, 2f) with invalid slots, the safety filter's QPs batched as it does them.
Then each agent sends its own. A batch of one is the standalone agent's. So are hold and
brake commands among neighbours (waiting for ``start``, holding, braking for stale
neighbours): their safety filter, per agent about five times the cost of a batched
agent's, runs once for all the agents that share the filter, on the commands the agents
computed (:attr:`~swarm_bridge.agent.tick.Decision.safety`).

The neighbours of those flock-law decisions are selected in the batch too, all in one call
(:func:`~swarm_bridge.share.neighbours.select_many`, each agent's own selection, element for
element), from one snapshot of the neighbour table read once the batch's own states are
out: a session's own puts reach its own subscription at once, so the agents of one tick
group see each other's states of this tick, not the last one's (a period, 50 ms, younger:
a sixth of a worker's neighbour states at N = 200 came from its own tick group), and any
other state that arrived while the group stepped; each agent's decision is completed
among its own (:meth:`~swarm_bridge.agent.tick.ControlTick.among`) before the law's call.
One select per agent was about a sixth of a tick at N = 200. So are the consensus steps of
agents that navigate by agreed centroid estimates
(:class:`~swarm_bridge.agent.tick.ConsensusStep`): one
:func:`~swarm_bridge.flock.centroid.agents_consensus_step` call per law, where each agent's
own step was about a fifth of a navigating tick.

The agents' state publications wait in the batch too (:meth:`LawBatch.publish`) and go out
first in :meth:`LawBatch.run`, back to back: Zenoh's transmission pipeline wakes its
sending thread for the first sample of a burst and batches the rest, where one put every
few hundred microseconds woke it for each (about 35 us of the caller's CPU per put in a
SITL worker's client session receiving 3,500 samples/s, 8 us in bursts of 16: the wake-up
is a system call, and on a loaded machine the woken thread preempts the caller).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

import msgspec
import numpy as np

from swarm_bridge.agent.tick import ConsensusStep, ControlTick, Decision
from swarm_bridge.flock.centroid import agent_consensus_step, agents_consensus_step
from swarm_bridge.flock.law import flock_command
from swarm_bridge.flock.stale import SlotMargin
from swarm_bridge.share.neighbours import Neighbours, NeighbourTable, StateTable, select_many

if TYPE_CHECKING:
    from swarm_bridge.share.bus import SwarmBus

log = logging.getLogger("swarm_bridge.agent")

Sender = Callable[[Decision, np.ndarray | None], None]
"""Sends one agent's command (f,) m/s^2 ENU for its decision (None: the batched call
failed, the agent computes its own); never raises."""
Completer = Callable[[Decision, Neighbours | None], Decision | None]
"""Completes one agent's flock-law decision (:attr:`~swarm_bridge.agent.tick.Decision.selecting`)
among the neighbours the batch selected for it (None: the batched selection failed, the
agent selects its own); None if it could not (counted by the agent); never raises."""


class _Selecting(msgspec.Struct, frozen=True):
    """A flock-law decision whose neighbours the batch selects."""

    send: Sender
    decision: Decision
    selector: NeighbourTable
    bus: SwarmBus
    dim: int
    complete: Completer


def padded(decisions: list[Decision]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Own states (M, 2f), neighbour states (M, Q, 2f) and their validity (M, Q) of
    ``decisions`` for one call; an empty slot holds the agent's own state (as the diagonal
    of :func:`~swarm_bridge.flock.law.swarm_command`), marked invalid."""
    return padded_states([d.own for d in decisions], [d.neighbours for d in decisions])


def padded_states(owns: list[np.ndarray], neighbours: list[np.ndarray | None]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`padded` of own states (2f,) and their neighbours' (q, 2f) (None: none)."""
    own = np.stack(owns)
    counts = [0 if n is None else len(n) for n in neighbours]
    slots = max(counts, default=0)
    others = np.repeat(own[:, None, :], slots, axis=1)
    valid = np.zeros((len(owns), slots), dtype=bool)
    for k, (states, count) in enumerate(zip(neighbours, counts, strict=True)):
        if count:
            others[k, :count] = states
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
    """Decisions waiting for the flock law or the safety filter, computed together by
    :meth:`run`, and state publications waiting to be made."""

    def __init__(self) -> None:
        self._pending: list[tuple[Sender, Decision]] = []
        self._selecting: list[_Selecting] = []
        self._puts: list[Callable[[], None]] = []
        self._tables: dict[int, StateTable] = {}

    def table(self, bus: SwarmBus) -> StateTable:
        """The neighbour table of ``bus`` (:meth:`~swarm_bridge.share.bus.SwarmBus.table`)
        as first read during this batch: the agents stepped together decide on one
        snapshot (at most the few milliseconds of their steps older than their own read
        would be), so that :meth:`run` selects all their neighbours in one call."""
        table = self._tables.get(id(bus))
        if table is None:
            table = self._tables[id(bus)] = bus.table()
        return table

    def publish(self, put: Callable[[], None]) -> None:
        """Leave a state publication (``put``, which never raises) to :meth:`run`."""
        self._puts.append(put)

    def add(self, send: Sender, decision: Decision) -> None:
        """Leave ``decision`` (its ``law`` or ``safety`` set) to compute; ``send`` gets
        the command."""
        assert decision.pending and decision.neighbours is not None
        self._pending.append((send, decision))

    def add_selecting(self, send: Sender, decision: Decision, selector: NeighbourTable,
                      bus: SwarmBus, dim: int, complete: Completer) -> None:
        """Leave a flock-law ``decision`` whose neighbours are still to select (by
        ``selector`` from the table of ``bus``, for a ``dim``-D flock): :meth:`run` reads
        each bus's table once the publications are out and selects those of every such
        decision in one call per bus, ``complete`` makes each the decision among them,
        and its command is computed with the others'."""
        assert decision.selecting
        self._selecting.append(_Selecting(send, decision, selector, bus, dim, complete))

    def run(self) -> None:
        """Make the pending publications, then compute every pending command, one call
        per law and one per safety filter, and send each; never raises (after a failed
        batched call each agent computes its own, so an error is counted by the agent it
        belongs to)."""
        puts, self._puts = self._puts, []
        for put in puts:
            put()
        self._tables = {}
        selecting, self._selecting = self._selecting, []
        pending, self._pending = self._pending + _selected(selecting), []
        groups: dict[tuple[bool, int, bool], list[tuple[Sender, Decision]]] = {}
        for item in pending:  # per law (agreed centroid estimates or each agent's own: two
            decision = item[1]  # calls) and per safety filter of hold and brake commands
            key = ((True, id(decision.law), decision.centroid is None) if decision.law is not None
                   else (False, id(decision.safety), True))
            groups.setdefault(key, []).append(item)
        for items in groups.values():
            decisions = [d for _, d in items]
            try:
                commands = _commands(decisions)
            except Exception:
                log.exception("batched %s of %d agents failed: one by one",
                              "flock command" if decisions[0].law is not None
                              else "safety filter", len(items))
                commands = None
            for k, (send, decision) in enumerate(items):
                send(decision, None if commands is None else commands[k])


def _selected(selecting: list[_Selecting]) -> list[tuple[Sender, Decision]]:
    """The decisions of ``selecting`` among their neighbours, selected in one call per
    bus and flock dimension (:func:`~swarm_bridge.share.neighbours.select_many`) from the
    bus's table as it is now; the ones their agents could not complete are left out."""
    groups: dict[tuple[int, int], list[_Selecting]] = {}
    for item in selecting:
        groups.setdefault((id(item.bus), item.dim), []).append(item)
    tables: dict[int, StateTable] = {}
    out = []
    for items in groups.values():
        first = items[0]
        try:
            table = tables.get(id(first.bus))
            if table is None:
                table = tables[id(first.bus)] = first.bus.table()
            selected: list[Neighbours | None] = list(select_many(
                table, [i.selector for i in items], [i.decision.now for i in items],
                first.dim))
        except Exception:
            log.exception("batched neighbour selection of %d agents failed: one by one",
                          len(items))
            selected = [None] * len(items)
        completed = []
        for item, neighbours in zip(items, selected, strict=True):
            decision = item.complete(item.decision, neighbours)
            if decision is not None:
                completed.append((item.send, decision))
        out.extend(_agreed(completed))
    return out


def _agreed(items: list[tuple[Sender, Decision]]) -> list[tuple[Sender, Decision]]:
    """``items`` with their decisions' consensus steps computed, one call per law and
    leak (:func:`~swarm_bridge.flock.centroid.agents_consensus_step`; a group of one by
    the agent's own step), and the agreed estimates set; a decision whose step fails
    alone is left out (logged)."""
    groups: dict[tuple[int, float], list[int]] = {}
    for k, (_, decision) in enumerate(items):
        step = decision.consensus
        if step is not None:
            groups.setdefault((id(step.law), step.leak), []).append(k)
    if not groups:
        return items
    out: list[tuple[Sender, Decision] | None] = list(items)
    for members in groups.values():
        steps = [s for k in members if (s := items[k][1].consensus) is not None]
        try:
            results = _consensus(steps) if len(steps) > 1 else None
        except Exception:
            log.exception("batched consensus step of %d agents failed: one by one",
                          len(steps))
            results = None
        for j, k in enumerate(members):
            send, decision = items[k]
            step = decision.consensus
            assert step is not None
            try:
                mixed, degree = (results[0][j], float(results[1][j])) if results is not None \
                    else agent_consensus_step(step.law, step.own, step.others, step.valid,
                                              step.offset, step.others_offset,
                                              step.others_degree, step.dt, step.published,
                                              step.leak)
                out[k] = (send, msgspec.structs.replace(decision, consensus=None,
                                                    centroid=step.done(mixed, degree)))
            except Exception:
                log.exception("consensus step failed: no command at this tick")
                out[k] = None
    return [item for item in out if item is not None]


def _consensus(steps: list[ConsensusStep]) -> tuple[np.ndarray, np.ndarray]:
    """The new offsets (M, f) and degrees (M,) of consensus steps of one law and leak."""
    first = steps[0]
    f = first.law.dim
    own, others, valid = padded_states([s.own for s in steps], [s.others for s in steps])
    slots = others.shape[1]
    seen = np.zeros_like(valid)
    offsets, degrees = np.zeros((len(steps), slots, f)), np.zeros((len(steps), slots))
    for k, step in enumerate(steps):
        count = step.valid.shape[0]
        seen[k, :count] = step.valid
        offsets[k, :count] = step.others_offset
        degrees[k, :count] = step.others_degree
    return agents_consensus_step(
        first.law, own, others, seen, np.stack([s.offset for s in steps]), offsets, degrees,
        np.array([s.dt for s in steps]), np.array([s.published for s in steps]), first.leak)


def _commands(decisions: list[Decision]) -> np.ndarray:
    """The commands (M, f) of decisions that share their law (or, with none, their safety
    filter)."""
    if len(decisions) == 1:
        return ControlTick.command_of(decisions[0])[None, :]
    own, others, valid = padded(decisions)
    margin = padded_margin(decisions, others.shape[1])
    law, safety = decisions[0].law, decisions[0].safety
    if law is not None:
        centroid = (None if decisions[0].centroid is None
                    else np.stack([d.centroid for d in decisions]))  # type: ignore[misc]
        return np.asarray(flock_command(law, own, others, valid, margin, centroid), dtype=float)
    assert safety is not None
    nominal = np.stack([d.command for d in decisions])
    alone = np.empty((len(decisions), 0, own.shape[1]))  # the filter's own constraints
    commands = np.array(safety(own, alone, valid[:, :0], nominal, None), dtype=float)
    near = valid.any(axis=1)  # with neighbours: filtered against them too
    if near.any():
        kept = None if margin is None else SlotMargin(margin.distance[near], margin.speed[near])
        commands[near] = safety(own[near], others[near], valid[near], commands[near], kept)
    return commands
