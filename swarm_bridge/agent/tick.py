"""One control tick: own state, neighbours, command, setpoint.

- :func:`enu_state`, :func:`plausible`: the vehicle's ENU position and velocity from
  GLOBAL_POSITION_INT (never LOCAL_POSITION_NED, whose origin is each autopilot's own).
- :class:`Neighbourhood`: the neighbours' states at decision time, non-finite ones dropped
  and counted.
- :class:`ControlTick`: flock or hold (:mod:`swarm_bridge.agent.control`), the altitude
  hold of a planar flock, and the setpoint sent in the form the autopilot follows
  (:mod:`swarm_bridge.link.setpoint_form`, chosen once the flavour is known); a non-finite
  command is skipped and counted, never sent.
- Braking (:class:`BrakeCause`), counted in the stats and shown in the status line: while
  flocking with no neighbour state newer than ``agent.neighbour_timeout`` (the Zenoh router
  gone, this agent cut off) the law hovers the vehicle where braking began; with no own fix
  newer than ``agent.max_age``, or at a tick more than ``agent.max_lateness`` periods late
  (the agent or vehicle-sim starved of CPU), the agent knows too little, or is too late, to
  compute a command, and the autopilot's own velocity loop brakes the vehicle to a hover
  (:meth:`ControlTick.stop`, a zero-velocity setpoint both flavours hold), at every tick
  while the cause lasts; so it does in the air with a live neighbour within
  ``agent.old_neighbour_range`` whose state is older than ``agent.old_neighbour_age``.
  Each flies on (flocks, holds) as soon as its cause is gone. Every brake is counted; its
  begin and end are logged at most once per :data:`BRAKE_LOG_INTERVAL` for each cause (an
  overloaded worker's agents brake and fly on many times a second, and their log lines
  cost CPU the ticks need).
- With ``agent.age_margin`` the safety filter gets, with the neighbour states, what their
  ages and the own fix's leave unknown (:mod:`swarm_bridge.flock.stale`).
- Agreed centroid estimates (``spaced`` navigating, ``spaced.consensus_rate`` > 0,
  :mod:`swarm_bridge.flock.centroid`): while flocking the tick keeps the offset z_i of its
  estimate, mixes it once per tick with the last records (z_j, D_j) of the neighbours in
  sight that sent one, and the law navigates by ``p_i + z_i``; the state goes out with
  (z_i, D_i) attached. With no such neighbour in sight (older peers only, or alone) the
  law uses the agent's own estimate with the goal tolerance, as without consensus.

Frames: swarm ENU (m, m/s, m/s^2) inside, NED on the link; times UNIX epoch s.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import msgspec
import numpy as np

from swarm_bridge.agent.control import (
    filtered_hold,
    full_accel,
    hold_nominal,
    horizontal_command,
    law_with_goal,
)
from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.agent.stats import AgentStats
from swarm_bridge.flock.centroid import agent_consensus_step, consensus_enabled
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.flock.safety import SafetyFilter
from swarm_bridge.flock.stale import SlotMargin, age_margin
from swarm_bridge.frames import GlobalFix, SwarmFrame
from swarm_bridge.link import LinkError
from swarm_bridge.link.interface import AutopilotLink
from swarm_bridge.link.setpoint_form import SetpointForm, setpoint_form_for
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.neighbours import Neighbours, NeighbourTable, StateTable

if TYPE_CHECKING:
    from swarm_bridge.agent.batch import LawBatch

MAX_POSITION = 1.0e6
"""m; a larger own position is implausible telemetry."""
MAX_SPEED = 200.0
"""m/s; a faster own velocity is implausible telemetry."""
_sum, _min = np.add.reduce, np.minimum.reduce


def enu_state(fix: GlobalFix, frame: SwarmFrame) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) ENU m, velocity (3,) ENU m/s) of a fix in the swarm frame (the
    velocity's axes swapped and down negated as :data:`~swarm_bridge.frames.NED_TO_ENU`
    turns them, without a matrix product: the same values for a finite velocity, and no
    negative zero)."""
    north, east, down = fix.velocity_ned.tolist()
    return frame.to_enu(fix.lat, fix.lon, fix.alt), np.array((east, north, 0.0 - down))


def plausible(position: np.ndarray, velocity: np.ndarray) -> bool:
    """Finite, and within :data:`MAX_POSITION` of the origin and :data:`MAX_SPEED`
    (scalar checks: two three-vectors a tick; a NaN or infinite value fails the bounds,
    as its norm does)."""
    x, y, z = position.tolist()
    return (abs(x) < MAX_POSITION and abs(y) < MAX_POSITION and abs(z) < MAX_POSITION
            and math.hypot(*velocity.tolist()) < MAX_SPEED)


class Neighbourhood:
    """The neighbours an agent sees on the bus, as (q, 2f) ENU states at decision time."""

    def __init__(self, table: NeighbourTable, bus: SwarmBus, dim: int,
                 stats: AgentStats) -> None:
        self.table = table
        self.bus = bus
        self.dim = dim
        self.stats = stats
        self.last: Neighbours | None = None
        """The neighbours of the last decision (for the status line)."""
        self.heard: float | None = None
        """UNIX time (s) of the newest neighbour state seen (None before any)."""
        self.ages = np.empty(0)
        """Ages (q,) s of the states the last :meth:`states` returned."""
        self.offsets = np.empty((0, dim))
        """Centroid offsets z_j (q, f) m ENU of the states the last :meth:`states` returned."""
        self.degrees = np.empty(0)
        """Their degrees D_j (q,), -1 where a state came without a centroid record."""
        self._read: tuple[float, StateTable] | None = None  # (now, the table read then)

    def snapshot(self, now: float, batch: LawBatch | None = None) -> StateTable:
        """The bus's table, read once per decision instant ``now`` (UNIX s): the
        old-neighbour check and the selection of one tick share it. With a ``batch``, the
        table the batch read first (:meth:`~swarm_bridge.agent.batch.LawBatch.table`): the
        agents stepped together select from one table, in one call."""
        if batch is not None:
            return batch.table(self.bus)
        read = self._read
        if read is None or read[0] != now:
            read = self._read = (now, self.bus.table())
        return read[1]

    def select(self, now: float, batch: LawBatch | None = None) -> Neighbours:
        """The neighbours at UNIX time ``now`` as the table selects them, before
        :meth:`accept` (the table of :meth:`snapshot`)."""
        return self.table.select(self.snapshot(now, batch), now, self.dim)

    def states(self, now: float, batch: LawBatch | None = None) -> np.ndarray:
        """Fresh neighbour states (q, 2f) at UNIX time ``now``; non-finite rows dropped."""
        return self.accept(self.select(now, batch), now)

    def accept(self, neighbours: Neighbours, now: float) -> np.ndarray:
        """The states (q, 2f) of the ``neighbours`` selected at UNIX time ``now``,
        non-finite rows dropped and counted; remembered as the last decision's (ages,
        records, the newest state heard)."""
        states, ages = neighbours.states, neighbours.ages
        self.last = neighbours
        self.ages = ages
        self.offsets, self.degrees = neighbours.offsets, neighbours.degrees
        if not len(neighbours):
            return states
        # one sum is not finite if any term is not (the fast path, or a batch's selection
        # checked all its agents' at once); the full check tells an overflowing sum of
        # huge finite values from a NaN or an infinity (ufuncs' reduce, not the methods:
        # their Python wrappers cost more than the sums)
        if not neighbours.finite and not math.isfinite(_sum(states.ravel())) \
                and not np.isfinite(states).all():
            good = np.isfinite(states).all(axis=1)
            self.stats.neighbours_dropped += int(np.count_nonzero(~good))
            states, ages = states[good], ages[good]
            self.ages = ages
            self.offsets, self.degrees = self.offsets[good], self.degrees[good]
        youngest = neighbours.youngest
        newest = now - (float(_min(neighbours.ages)) if youngest is None else youngest)
        self.heard = newest if self.heard is None else max(self.heard, newest)
        self.stats.neighbour_ages.extend(ages)
        return states

    def old_near(self, now: float, position: np.ndarray, reach: float, age: float,
                 batch: LawBatch | None = None) -> tuple[int, float, float] | None:
        """The nearest live neighbour whose newest state is older than ``age`` s within
        ``reach`` m of ``position`` (ENU, the flock's axes), its last position advanced as
        the table does, as (sysid, age s, distance m); None if there is none, or if no
        neighbour is younger (a neighbourhood that falls silent together, the bus lost, is
        the law's brake at ``agent.neighbour_timeout``, :attr:`BrakeCause.NEIGHBOURS`).
        ``batch``: the table of :meth:`snapshot`."""
        table = self.snapshot(now, batch)
        if not now - table.oldest() > age:  # the common case: no state that old at all
            return None
        ages = now - table.time
        others = table.present.copy()
        others[self.table.own_sysid] = False
        rows = np.flatnonzero(others & (ages > age))
        if not rows.size or not np.any(others & ~(ages > age)):
            return None
        f = self.dim
        ahead = np.minimum(ages[rows], self.table.max_extrapolation)[:, None]
        last = table.block(f)[:, rows].T
        offset = last[:, :f] + last[:, f:] * ahead - position[:f]
        distance = np.sqrt(np.einsum("qf,qf->q", offset, offset))
        k = int(np.argmin(distance))
        if not distance[k] <= reach:
            return None
        return int(rows[k]), float(ages[rows[k]]), float(distance[k])

    def silence(self, now: float, since: float) -> float:
        """Seconds at UNIX time ``now`` since the newest neighbour state, or since ``since``
        (s, UNIX) if that is later (no neighbour heard since then counts from ``since``)."""
        return now - max(since, -np.inf if self.heard is None else self.heard)


class BrakeCause(enum.Enum):
    """Why an agent brakes (the value is the status line's ``braking=``)."""

    NEIGHBOURS = "stale-neighbours"
    """Flocking with no neighbour state newer than ``agent.neighbour_timeout``: the law
    hovers the vehicle at the point where braking began (the own state is known)."""
    OWN_FIX = "stale-own-fix"
    """No own fix newer than ``agent.max_age``: zero velocity through the autopilot."""
    LATE_TICK = "late-tick"
    """A tick more than ``agent.max_lateness`` periods late: zero velocity through the
    autopilot, whose velocity target is safe to hold however long the next tick takes."""
    OLD_NEIGHBOUR = "old-neighbour"
    """In the air (ready, flocking, holding) with a live neighbour within
    ``agent.old_neighbour_range`` whose newest state is older than
    ``agent.old_neighbour_age``, while another one's is younger: zero velocity through the
    autopilot. The safety filter would have to keep a wide margin for what that neighbour
    may have done meanwhile (older than ``agent.max_age`` it no longer sees it at all), and
    an overloaded agent holds whatever command it sends for longer than a tick."""


BRAKE_LOG_INTERVAL = 5.0
"""s: a brake of one cause is logged (begin and end) at most this often."""

RESUMED = {BrakeCause.NEIGHBOURS: "fresh neighbour states again: flocking resumed",
           BrakeCause.OWN_FIX: "fresh own fix again: braking over",
           BrakeCause.LATE_TICK: "ticks on time again: braking over",
           BrakeCause.OLD_NEIGHBOUR: "no old neighbour near any more: braking over"}
"""What the log says when a brake's cause is gone."""


class ConsensusStep(msgspec.Struct, frozen=True):
    """One agent's consensus step still to compute: the arguments of
    :func:`~swarm_bridge.flock.centroid.agent_consensus_step` (``valid``: the neighbours
    that sent a record; ``dt`` s; ``published`` the degree its neighbours hold), and
    ``done``, which keeps the new offset and degree and gives the agreed estimate (f,)
    ENU m to navigate by, or None (the agent's own estimate)."""

    law: FlockLaw
    own: np.ndarray
    others: np.ndarray
    valid: np.ndarray
    offset: np.ndarray
    others_offset: np.ndarray
    others_degree: np.ndarray
    dt: float
    published: float
    leak: float
    done: Callable[[np.ndarray, float], np.ndarray | None]


class Decision(msgspec.Struct, frozen=True):
    """One tick's command, or what it is computed from (a frozen struct: two a tick, built
    in a tenth of a frozen dataclass's time).

    ``own`` (2f,) is the state the command is for (ENU m, m/s, extrapolated to ``now``),
    ``position``/``velocity`` (3,) the same in full. When ``law`` is set the command is
    the flock law's for ``own`` among ``neighbours`` (q, 2f), still to compute (a host
    computes those of many agents in one batched call, :mod:`swarm_bridge.agent.batch`),
    their safety filter keeping ``margin`` (what the states' ages leave unknown, (q,)
    per neighbour, :mod:`swarm_bridge.flock.stale`; None: no filter or
    ``agent.age_margin`` off), navigating by the agreed centroid estimate ``centroid``
    (f,) ENU m (None: the agent's own estimate; a batch computes it from ``consensus``,
    the tick's consensus step, first); otherwise ``command`` (f,) m/s^2 is the
    hold or brake command, final, or, when ``safety`` is set, still to filter: by the
    filter's own constraints (as the law applies them with no neighbours), then against
    ``neighbours`` (keeping ``margin``; none: the first step alone), batched as the law's.
    """

    now: float
    position: np.ndarray
    velocity: np.ndarray
    own: np.ndarray
    law: FlockLaw | None = None
    neighbours: np.ndarray | None = None
    command: np.ndarray | None = None
    margin: SlotMargin | None = None
    safety: SafetyFilter | None = None
    centroid: np.ndarray | None = None
    consensus: ConsensusStep | None = None

    @property
    def pending(self) -> bool:
        """The command is still to compute: the law's, or the safety filter's."""
        return self.law is not None or self.safety is not None

    @property
    def selecting(self) -> bool:
        """The flock law's decision before its neighbours are selected (a batch selects
        them, :meth:`ControlTick.among` completes it)."""
        return self.law is not None and self.neighbours is None


class ControlTick:
    """The command of one tick, sent in the autopilot's setpoint form.

    Parameters
    ----------
    link:
        Where the setpoint goes.
    law:
        The flock law (its goal moves with ``goto``).
    config:
        The ``[agent]`` section (altitude-hold gains, extrapolation limit).
    dim:
        The flock's dimension f (2: planar plus altitude hold, or 3).
    altitude:
        The flight altitude (m, ENU up): a planar flock's held altitude, a 3-D flock's
        ``goto`` altitude.
    neighbours_expected:
        The swarm has other members (``swarm.n > 1``): flocking without fresh neighbour
        states means braking.
    takeoff_altitude:
        Where the climb ends (m, ENU up; default ``altitude``): each vehicle of a 3-D
        flock may have its own (``agent.altitude``).
    """

    def __init__(self, link: AutopilotLink, law: FlockLaw, config: AgentConfig, dim: int,
                 altitude: float, stats: AgentStats, log: AgentLog, *,
                 neighbours_expected: bool = True,
                 takeoff_altitude: float | None = None) -> None:
        self.link = link
        self.law = law
        self.config = config
        self.dim = dim
        self.altitude = altitude
        self.takeoff_altitude = altitude if takeoff_altitude is None else takeoff_altitude
        self.stats = stats
        self.log = log
        self.hold_law: FlockLaw | None = None
        """The law with its destination at the hold point (None until latched)."""
        self.form: SetpointForm | None = None
        """How the setpoint goes out (None until :meth:`use_form_for` is told the flavour)."""
        self.neighbours_expected = neighbours_expected
        self.brake_cause: BrakeCause | None = None
        """Why the agent brakes (None while it does not)."""
        self.brake_law: FlockLaw | None = None
        """The law with its destination where a :attr:`BrakeCause.NEIGHBOURS` brake began."""
        self.flocking_since: float | None = None
        """UNIX time (s) the current stretch of flocking began."""
        self.offset: np.ndarray | None = None
        """The agreed centroid estimate's offset z_i (f,) m ENU from the own position
        (None: not flocking, or no consensus); 0 when a stretch of flocking begins."""
        self.degree = 0.0
        """D_i, the sum of the sight weights of the last consensus step."""
        self._mixed_at = 0.0  # UNIX s of the last consensus step
        self._brake_logged = False  # the current brake's begin was logged (so is its end)

    def use_form_for(self, flavour: str, frame: SwarmFrame) -> None:
        """Choose the setpoint form of an autopilot of ``flavour`` in the swarm ``frame``."""
        self.form = setpoint_form_for(flavour, frame)

    @property
    def braking(self) -> bool:
        """The agent brakes (:attr:`brake_cause`) instead of flying its command."""
        return self.brake_cause is not None

    def stop(self, cause: BrakeCause, why: str) -> None:
        """Brake through the autopilot's own velocity loop for ``cause`` (not
        :attr:`BrakeCause.NEIGHBOURS`): the form's zero-velocity setpoint, sent at every
        tick while the cause lasts; ``why`` (the fix's age, the tick's lateness) is logged
        when braking begins. A failed send is counted, never raised."""
        assert cause is not BrakeCause.NEIGHBOURS, "the law brakes for stale neighbours"
        self._begin_brake(cause, why)
        self.brake_law = None
        assert self.form is not None, "setpoint form chosen when the autopilot was heard"
        try:
            self.form.stop(self.link)
            self.stats.setpoints_sent += 1
            self.stats.brake_setpoints += 1
        except (LinkError, ValueError, OSError) as exc:
            self.stats.errors += 1
            self.log.every("send", 5.0, "brake setpoint not sent: %s", exc)

    def _begin_brake(self, cause: BrakeCause, why: str) -> None:
        """Count and log a brake that begins (a change of cause is a new one)."""
        if self.brake_cause is cause:
            return
        self.brake_cause = cause
        self.stats.count_brake(cause.value)
        self._brake_logged = self.log.every(
            f"brake {cause.value}", BRAKE_LOG_INTERVAL, "%s: braking to a hover%s", why,
            " through the autopilot's velocity loop" if cause is not BrakeCause.NEIGHBOURS
            else "")

    def _end_brake(self, log: bool = True) -> None:
        """The brake's cause is gone: fly the command again (said in the log if ``log``)."""
        if self.brake_cause is not None and log and self._brake_logged:
            self.log.warning("%s", RESUMED[self.brake_cause])
        self.brake_cause = None
        self.brake_law = None

    def goto(self, target: tuple[float, float]) -> None:
        """Move the flock's destination to ENU (x, y) m (at the flight altitude in 3-D)."""
        point = np.array([target[0], target[1]] + ([self.altitude] if self.dim == 3 else []))
        self.law = law_with_goal(self.law, point)

    def hold_at(self, position: np.ndarray, climb: bool = False) -> None:
        """Hold at ``position`` (ENU m); with ``climb``, at the take-off altitude above it."""
        point = np.array(position[: self.dim], dtype=float)
        if self.dim == 3 and climb:
            point[2] = self.takeoff_altitude
        self.hold_law = law_with_goal(self.law, point)

    def fly(self, now: float, position: np.ndarray, velocity: np.ndarray, fix_time: float,
            neighbourhood: Neighbourhood, flocking: bool, climbing: bool) -> None:
        """Compute this tick's command from the own state (ENU, measured at ``fix_time``)
        and send it: the flock law when ``flocking``, else hold (latched at the position,
        at the flight altitude when ``climbing``, if no hold point is set)."""
        decision = self.decide(now, position, velocity, fix_time, neighbourhood, flocking,
                               climbing)
        self.send(decision, self.command_of(decision))

    @staticmethod
    def command_of(decision: Decision) -> np.ndarray:
        """The decision's command (f,) m/s^2 ENU, computed alone if it is the law's or
        still to filter."""
        if decision.law is None:
            assert decision.command is not None
            if decision.safety is None:
                return decision.command
            assert decision.neighbours is not None
            return filtered_hold(decision.safety, decision.own, decision.neighbours,
                                 decision.command, decision.margin)
        assert decision.neighbours is not None
        return horizontal_command(decision.law, decision.own, decision.neighbours,
                                  decision.margin, decision.centroid)

    def decide(self, now: float, position: np.ndarray, velocity: np.ndarray, fix_time: float,
               neighbourhood: Neighbourhood, flocking: bool, climbing: bool,
               batch: LawBatch | None = None) -> Decision:
        """This tick's :class:`Decision` (see :meth:`fly`): hold and brake commands are
        computed here, the flock law's is left to compute, and so is the safety filter
        of a hold or brake command among neighbours. With a ``batch`` the neighbours are
        those of the batch's table, and the flock law's decision is returned before its
        neighbours are selected (:attr:`Decision.selecting`): the batch selects those of
        all its agents in one call, and :meth:`among` completes each."""
        advance = min(max(now - fix_time, 0.0), self.config.max_extrapolation)
        # in floats (the same operations as on the arrays): three vectors built, not six
        px, py, pz = position.tolist()
        vx, vy, vz = velocity.tolist()
        px, py, pz = px + vx * advance, py + vy * advance, pz + vz * advance
        position = np.array((px, py, pz))
        own = np.array((px, py, vx, vy) if self.dim == 2 else (px, py, pz, vx, vy, vz))
        if self.brake_cause in (BrakeCause.OWN_FIX, BrakeCause.LATE_TICK,
                                BrakeCause.OLD_NEIGHBOUR):
            self._end_brake()
        if not flocking:
            self.flocking_since = None
            self.offset = None
            self._end_brake(log=False)
        elif self.flocking_since is None:
            self.flocking_since = now
        if flocking and not self._brake(now, position, neighbourhood):
            decision = Decision(now, position, velocity, own, law=self.law)
            if batch is not None:
                return decision
            return self.among(decision, neighbourhood, neighbourhood.select(now), now - fix_time)
        if flocking:  # braking: the states tell when to fly on
            hold_law = self.brake_law
            others = neighbourhood.states(now, batch)
        else:
            if self.hold_law is None:
                self.hold_at(position, climb=climbing)
            hold_law = self.hold_law
            others = (neighbourhood.states(now, batch) if self.law.safety is not None
                      else np.empty((0, own.shape[0])))  # the filter alone uses them
        assert hold_law is not None
        command = hold_nominal(hold_law, own)
        if hold_law.safety is None:
            return Decision(now, position, velocity, own, command=command)
        return Decision(now, position, velocity, own, neighbours=others, command=command,
                        margin=self._margin(neighbourhood, others, now - fix_time, own),
                        safety=hold_law.safety)

    def among(self, decision: Decision, neighbourhood: Neighbourhood, neighbours: Neighbours,
              own_age: float, batch: bool = False) -> Decision:
        """The flock law's ``decision`` (:attr:`Decision.selecting`) among the
        ``neighbours`` selected at its instant, with the safety margin their ages and the
        own fix's (``own_age`` s) leave and this tick's consensus step (for a ``batch``,
        left in :attr:`Decision.consensus`)."""
        now, own = decision.now, decision.own
        others = neighbourhood.accept(neighbours, now)
        margin = self._margin(neighbourhood, others, own_age, own)
        if batch:
            return Decision(now, decision.position, decision.velocity, own, law=decision.law,
                            neighbours=others, margin=margin,
                            consensus=self.consensus(now, own, others, neighbourhood))
        return Decision(now, decision.position, decision.velocity, own, law=decision.law,
                        neighbours=others, margin=margin,
                        centroid=self._agree(now, own, others, neighbourhood))

    def centroid_record(self) -> tuple[tuple[float, float, float], float] | None:
        """What the next published state carries of the agreed estimate: (z_i as ENU x, y,
        z m, D_i), or None (not flocking, or no consensus)."""
        if self.offset is None:
            return None
        z = self.offset.tolist()
        return (z[0], z[1], z[2] if self.dim == 3 else 0.0), self.degree

    def _agree(self, now: float, own: np.ndarray, others: np.ndarray,
               neighbourhood: Neighbourhood) -> np.ndarray | None:
        """One consensus step of the offset z_i with the neighbours ``others`` (q, 2f) that
        sent a centroid record; the agreed estimate (f,) ENU m to navigate by, or None (no
        consensus, the first tick of a stretch of flocking, or no such neighbour in sight:
        the agent's own estimate).

        Both sides of a pair should mix with the same values, or the sum of the offsets
        (the agreed point) drifts: the neighbours hold this agent's last published z_i
        (the current one: the state goes out before the step) and D_i (the previous
        step's), so the Metropolis weights use that D_i (or this tick's if larger: each
        step stays a convex combination), the step lasts the time since the last one (the
        neighbours mixed with the held z_i through a missed tick), and the first tick of a
        stretch publishes z_i = 0 without mixing (its neighbours mix with it from the
        next). What is left (the mixing of a pair's two sides at different ticks, while
        the estimates still disagree) ``agent.consensus_leak`` forgets."""
        step = self.consensus(now, own, others, neighbourhood)
        if step is None:
            return None
        return step.done(*agent_consensus_step(
            step.law, step.own, step.others, step.valid, step.offset, step.others_offset,
            step.others_degree, step.dt, step.published, step.leak))

    def consensus(self, now: float, own: np.ndarray, others: np.ndarray,
                  neighbourhood: Neighbourhood) -> ConsensusStep | None:
        """This tick's consensus step (see :meth:`_agree`) as its inputs, for the agent
        or a batch to compute; None without consensus."""
        law = self.law
        if not consensus_enabled(law):
            self.offset = None
            return None
        first = self.offset is None  # a new stretch: publish z = 0 once before mixing
        offset = np.zeros(self.dim) if first else self.offset
        elapsed, self._mixed_at = now - self._mixed_at, now
        return ConsensusStep(law, own, others, neighbourhood.degrees >= 0.0, offset,
                             neighbourhood.offsets, neighbourhood.degrees,
                             max(elapsed, 1.0 / self.config.rate), self.degree,
                             self.config.consensus_leak,
                             functools.partial(self._agreed, own, offset, first))

    def _agreed(self, own: np.ndarray, offset: np.ndarray, first: bool, mixed: np.ndarray,
                degree: float) -> np.ndarray | None:
        """Keep a step's new offset ``mixed`` and degree (only the degree on the
        stretch's ``first`` tick); the agreed estimate to navigate by, or None."""
        self.degree = float(degree)
        self.offset = offset if first else mixed
        return None if first or degree == 0.0 else own[: self.dim] + self.offset

    def _margin(self, neighbourhood: Neighbourhood, others: np.ndarray, own_age: float,
                own: np.ndarray) -> SlotMargin | None:
        """What the ages of the neighbour states ``others`` (q, 2f) and of the own fix
        (``own_age`` s; ``own`` (2f,) the state) leave unknown, for the safety filter
        (:mod:`swarm_bridge.flock.stale`, bounded by the filter's acceleration bound);
        None without a filter or with ``agent.age_margin`` off."""
        safety = self.law.safety
        if safety is None or not self.config.age_margin:
            return None
        f = self.dim
        speeds = np.sqrt(np.einsum("qf,qf->q", others[:, f:], others[:, f:]))
        return age_margin(neighbourhood.ages, speeds, own_age,
                          math.sqrt(float(own[f:] @ own[f:])), safety.max_accel,
                          self.config.max_extrapolation)

    def send(self, decision: Decision, command: np.ndarray) -> None:
        """Send ``command`` (f,) m/s^2 ENU, with the altitude hold of a planar flock, in
        the autopilot's setpoint form; a non-finite one is skipped and counted."""
        position, velocity, now = decision.position, decision.velocity, decision.now
        cfg = self.config
        accel = full_accel(self.dim, command, float(position[2]), float(velocity[2]),
                           self.altitude, cfg.alt_kp, cfg.alt_kd, cfg.alt_max_accel)
        x, y, z = accel
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.stats.setpoints_skipped += 1
            self.log.every("nan", 5.0, "non-finite command %s: setpoint skipped", accel)
            return
        assert self.form is not None, "setpoint form chosen when the autopilot was heard"
        try:
            self.form.send(self.link, accel, position, velocity, now)
            self.stats.setpoints_sent += 1
        except (LinkError, ValueError, OSError) as exc:
            self.stats.errors += 1
            self.log.every("send", 5.0, "setpoint not sent: %s", exc)

    def _brake(self, now: float, position: np.ndarray, neighbourhood: Neighbourhood) -> bool:
        """Start or end braking from the age of the newest neighbour state; True to brake."""
        if not self.neighbours_expected:
            return False
        assert self.flocking_since is not None
        silence = neighbourhood.silence(now, self.flocking_since)
        timeout = self.config.neighbour_timeout
        if silence > timeout:
            if self.brake_law is None:
                self.brake_law = law_with_goal(self.law, np.array(position[: self.dim]))
                x, y, z = position.tolist()
                self._begin_brake(BrakeCause.NEIGHBOURS,
                                  f"no neighbour state newer than {silence:.1f} s "
                                  f"(agent.neighbour_timeout = {timeout:g} s) at "
                                  f"({x:.1f}, {y:.1f}, {z:.1f})")
            return True
        if self.brake_law is not None:
            self._end_brake()
        return False
