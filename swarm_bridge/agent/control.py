"""The agent's per-tick command: flock, hold or climb, plus altitude hold for planar flocks.

Every horizontal (or 3-D) command comes from the flocking core
(:func:`swarm_bridge.flock.agent_command`), never a re-implementation of the law:

- flocking: ``agent_command(law, own, neighbours)``;
- holding (waiting for ``start``, ``hold``, the climb): the same call with no neighbours
  and the navigation destination moved to the hold point, i.e. the law's brake plus its
  navigation term towards the point, limited to ``max_accel`` like every command, and
  with a safety filter filtered against the neighbours.

For planar flocks (f = 2) the vertical acceleration comes from a PD altitude hold.
Frames: swarm ENU (m, m/s, m/s^2).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from swarm_bridge.flock.law import FlockLaw, agent_command, flock_command
from swarm_bridge.flock.safety import SafetyFilter
from swarm_bridge.flock.stale import SlotMargin


def altitude_hold(z: float, vz: float, z_target: float, kp: float, kd: float,
                  limit: float) -> float:
    """Vertical acceleration (m/s^2, up) ``kp (z_t - z) - kd vz``, clipped to +-limit.

    ``z``, ``z_target`` in m (ENU up), ``vz`` in m/s, ``kp`` in 1/s^2, ``kd`` in 1/s.
    """
    return min(max(float(kp * (z_target - z) - kd * vz), -limit), limit)


def law_with_goal(law: FlockLaw, point: np.ndarray) -> FlockLaw:
    """``law`` with its navigation destination at ``point`` (f,) ENU m, velocity 0.

    The same law object for the same ``law`` and point (laws are immutable): agents that
    share a law and receive one ``goto`` share the new one, and their commands stay in
    one batch (:mod:`swarm_bridge.agent.batch`).
    """
    return _with_goal(law, tuple(float(v) for v in np.asarray(point, dtype=float).reshape(-1)))


@functools.lru_cache(maxsize=256)
def _with_goal(law: FlockLaw, point: tuple[float, ...]) -> FlockLaw:
    goal = np.concatenate([np.array(point), np.zeros(law.dim)])
    return dataclasses.replace(law, goal=goal)


def horizontal_command(law: FlockLaw, own: np.ndarray, neighbours: np.ndarray,
                       margin: SlotMargin | None = None,
                       centroid: np.ndarray | None = None) -> np.ndarray:
    """The flock command (f,) m/s^2 ENU of state ``own`` (2f,) among ``neighbours`` (q, 2f),
    known to the safety filter up to ``margin`` ((q,) per neighbour; None: exact),
    navigating by the agreed centroid estimate ``centroid`` (f,) ENU m (None: its own)."""
    if centroid is None:
        return np.asarray(agent_command(law, own, neighbours, margin), dtype=float)
    valid = np.ones((1, neighbours.shape[0]), dtype=bool)
    return np.asarray(flock_command(law, own[None, :], neighbours[None, :, :], valid,
                                    None if margin is None else margin.batch_of_one(),
                                    centroid[None, :])[0], dtype=float)


def hold_nominal(hold_law: FlockLaw, own: np.ndarray) -> np.ndarray:
    """The hold command (f,) m/s^2 ENU of state ``own`` (2f,) before any safety filter:
    the core with no neighbours, braking and returning to ``hold_law``'s destination,
    limited to ``max_accel``."""
    return horizontal_command(_unfiltered(hold_law), own, np.empty((0, own.shape[0])))


@functools.lru_cache(maxsize=256)
def _unfiltered(law: FlockLaw) -> FlockLaw:
    return law if law.safety is None else dataclasses.replace(law, safety=None)


def filtered(safety: SafetyFilter, own: np.ndarray, neighbours: np.ndarray,
             command: np.ndarray, margin: SlotMargin | None = None) -> np.ndarray:
    """``command`` (f,) of state ``own`` (2f,) through the safety filter against
    ``neighbours`` (q, 2f; none: the filter's own constraints alone, as the law applies
    it), known up to ``margin`` ((q,) per neighbour)."""
    valid = np.ones((1, len(neighbours)), dtype=bool)
    if margin is not None:
        margin = margin.batch_of_one()
    return safety(own[None, :], neighbours[None, :, :], valid, command[None, :], margin)[0]


def hold_command(hold_law: FlockLaw, own: np.ndarray, neighbours: np.ndarray,
                 margin: SlotMargin | None = None) -> np.ndarray:
    """Brake and return to ``hold_law``'s destination (f,): :func:`hold_nominal` through
    the law's safety filter, as the core applies it with no neighbours (speed, geofence,
    obstacles), then :func:`filtered` against ``neighbours`` (q, 2f), known up to
    ``margin`` ((q,) per neighbour), so that a holding or climbing vehicle still keeps
    clear of the others."""
    command = hold_nominal(hold_law, own)
    if hold_law.safety is None:
        return command
    return filtered_hold(hold_law.safety, own, neighbours, command, margin)


def filtered_hold(safety: SafetyFilter, own: np.ndarray, neighbours: np.ndarray,
                  command: np.ndarray, margin: SlotMargin | None = None) -> np.ndarray:
    """A hold or brake ``command`` (f,) of state ``own`` (2f,) through ``safety``: by its
    own constraints first (as the law applies them with no neighbours), then against
    ``neighbours`` (q, 2f; none: the first step alone), known up to ``margin``."""
    command = filtered(safety, own, neighbours[:0], command)
    if len(neighbours) == 0:
        return command
    return filtered(safety, own, neighbours, command, margin)


def full_accel(dim: int, command: np.ndarray, z: float, vz: float, z_target: float,
               kp: float, kd: float, limit: float) -> tuple[float, float, float]:
    """ENU acceleration (three floats, m/s^2): the core's command, plus altitude hold when
    ``dim == 2``."""
    values = np.asarray(command, dtype=float).ravel().tolist()  # floats, not numpy's
    if dim == 3:
        x, y, z_accel = values
        return x, y, z_accel
    x, y = values
    return x, y, altitude_hold(z, vz, z_target, kp, kd, limit)
