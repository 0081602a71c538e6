"""One control tick: own state, neighbours, command, setpoint.

- :func:`enu_state`, :func:`plausible`: the vehicle's ENU position and velocity from
  GLOBAL_POSITION_INT (never LOCAL_POSITION_NED, whose origin is each autopilot's own).
- :class:`Neighbourhood`: the neighbours' states at decision time, non-finite ones dropped
  and counted.
- :class:`ControlTick`: flock or hold (:mod:`swarm_bridge.agent.control`), the altitude
  hold of a planar flock, and the setpoint sent in the form the autopilot follows
  (:mod:`swarm_bridge.link.setpoint_form`, chosen once the flavour is known); a non-finite
  command is skipped and counted, never sent.

Frames: swarm ENU (m, m/s, m/s^2) inside, NED on the link; times UNIX epoch s.
"""

from __future__ import annotations

import numpy as np

from swarm_bridge.agent.control import full_accel, hold_command, horizontal_command, law_with_goal
from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.agent.stats import AgentStats
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.frames import NED_TO_ENU, GlobalFix, SwarmFrame
from swarm_bridge.link import LinkError
from swarm_bridge.link.interface import AutopilotLink
from swarm_bridge.link.setpoint_form import SetpointForm, setpoint_form_for
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.neighbours import Neighbours, NeighbourTable

MAX_POSITION = 1.0e6
"""m; a larger own position is implausible telemetry."""
MAX_SPEED = 200.0
"""m/s; a faster own velocity is implausible telemetry."""


def enu_state(fix: GlobalFix, frame: SwarmFrame) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) ENU m, velocity (3,) ENU m/s) of a fix in the swarm frame."""
    return frame.to_enu(fix.lat, fix.lon, fix.alt), NED_TO_ENU @ fix.velocity_ned


def plausible(position: np.ndarray, velocity: np.ndarray) -> bool:
    """Finite, and within :data:`MAX_POSITION` of the origin and :data:`MAX_SPEED`."""
    return bool(np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))
                and np.all(np.abs(position) < MAX_POSITION)
                and np.linalg.norm(velocity) < MAX_SPEED)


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

    def states(self, now: float) -> np.ndarray:
        """Fresh neighbour states (q, 2f) at UNIX time ``now``; non-finite rows dropped."""
        neighbours = self.table.states(self.bus.latest(), now, self.dim)
        states = neighbours.states
        good = np.all(np.isfinite(states), axis=1) if len(neighbours) else np.zeros(0, bool)
        if not np.all(good):
            self.stats.neighbours_dropped += int(np.count_nonzero(~good))
            states = states[good]
        self.last = neighbours
        self.stats.neighbour_ages.extend(neighbours.ages[good].tolist())
        return states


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
        The flight altitude (m, ENU up).
    """

    def __init__(self, link: AutopilotLink, law: FlockLaw, config: AgentConfig, dim: int,
                 altitude: float, stats: AgentStats, log: AgentLog) -> None:
        self.link = link
        self.law = law
        self.config = config
        self.dim = dim
        self.altitude = altitude
        self.stats = stats
        self.log = log
        self.hold_law: FlockLaw | None = None
        """The law with its destination at the hold point (None until latched)."""
        self.form: SetpointForm | None = None
        """How the setpoint goes out (None until :meth:`use_form_for` is told the flavour)."""

    def use_form_for(self, flavour: str, frame: SwarmFrame) -> None:
        """Choose the setpoint form of an autopilot of ``flavour`` in the swarm ``frame``."""
        self.form = setpoint_form_for(flavour, frame)

    def goto(self, target: tuple[float, float]) -> None:
        """Move the flock's destination to ENU (x, y) m (at the flight altitude in 3-D)."""
        point = np.array([target[0], target[1]] + ([self.altitude] if self.dim == 3 else []))
        self.law = law_with_goal(self.law, point)

    def hold_at(self, position: np.ndarray, climb: bool = False) -> None:
        """Hold at ``position`` (ENU m); with ``climb``, at the flight altitude above it."""
        point = np.array(position[: self.dim], dtype=float)
        if self.dim == 3 and climb:
            point[2] = self.altitude
        self.hold_law = law_with_goal(self.law, point)

    def fly(self, now: float, position: np.ndarray, velocity: np.ndarray, fix_time: float,
            neighbourhood: Neighbourhood, flocking: bool, climbing: bool) -> None:
        """Compute this tick's command from the own state (ENU, measured at ``fix_time``)
        and send it: the flock law when ``flocking``, else hold (latched at the position,
        at the flight altitude when ``climbing``, if no hold point is set)."""
        advance = min(max(now - fix_time, 0.0), self.config.max_extrapolation)
        position = position + velocity * advance
        own = np.concatenate([position[: self.dim], velocity[: self.dim]])
        if flocking:
            command = horizontal_command(self.law, own, neighbourhood.states(now))
        else:
            if self.hold_law is None:
                self.hold_at(position, climb=climbing)
            assert self.hold_law is not None
            others = (neighbourhood.states(now) if self.law.safety is not None
                      else np.empty((0, own.shape[0])))  # the filter alone uses them
            command = hold_command(self.hold_law, own, others)
        cfg = self.config
        accel = full_accel(self.dim, command, float(position[2]), float(velocity[2]),
                           self.altitude, cfg.alt_kp, cfg.alt_kd, cfg.alt_max_accel)
        if not np.all(np.isfinite(accel)):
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
