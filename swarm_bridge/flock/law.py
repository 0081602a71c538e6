"""The flock command: strategy, navigation and the command limit (DESIGN section 1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_bridge.flock.geometry import saturate
from swarm_bridge.flock.lqr import lqr_gain
from swarm_bridge.flock.obstacles import Cylinders
from swarm_bridge.flock.olfati_saber import OlfatiSaberConfig
from swarm_bridge.flock.params import FlockConfig, SafetyConfig, weight_matrix
from swarm_bridge.flock.safety import SafetyFilter
from swarm_bridge.flock.safety import load_solver as safety_solver
from swarm_bridge.flock.spaced import SpacedConfig
from swarm_bridge.flock.stale import SlotMargin
from swarm_bridge.flock.strategies import get_strategy


@dataclass(frozen=True, eq=False)
class FlockLaw:
    """Everything the flock command needs, with gains computed once.

    Distances in metres, ``max_accel`` in m/s^2, ``goal`` the destination state
    ``x_g = [p_g; v_g]`` (2f,) in the swarm ENU frame or ``None`` without navigation.
    ``safety`` is the barrier-certificate filter applied after the command limit, or
    ``None`` when ``[safety] enabled`` is false; ``olfati_saber`` and ``spaced`` hold
    those strategies' parameters; ``obstacles`` the vertical cylinders every agent
    knows (``[[obstacle]]``).
    """

    dim: int
    strategy: str
    K: np.ndarray
    K_g: np.ndarray
    goal: np.ndarray | None
    d: float
    c: float
    b: float
    aggregation: bool
    max_accel: float
    safety: SafetyFilter | None = None
    olfati_saber: OlfatiSaberConfig = field(default_factory=OlfatiSaberConfig)
    spaced: SpacedConfig = field(default_factory=SpacedConfig)
    obstacles: Cylinders = field(default_factory=lambda: Cylinders.of(()))

    @classmethod
    def from_sections(cls, flock: FlockConfig, dim: int, *,
                      safety: SafetyConfig | None = None,
                      olfati_saber: OlfatiSaberConfig | None = None,
                      spaced: SpacedConfig | None = None,
                      obstacles: tuple[tuple[float, float, float], ...] = (),
                      altitudes: tuple[float, float] | None = None,
                      load_solver: bool = True) -> FlockLaw:
        """Build the law from validated sections: ``[flock]``, the flock dimension f
        (``swarm.dim``), and optionally ``[safety]`` (the filter when it is enabled),
        the strategies' own sections (their defaults where not given), the obstacles
        ``(east, north, radius)``, m (``Config.obstacles``) and a 3-D flock's altitude
        bounds ``(floor, ceiling)``, m ENU up (``Config.altitude_bounds``: barriers of
        the filter). ``load_solver``: with a filter, import its QP solver now
        (:func:`~swarm_bridge.flock.safety.load_solver`; False: at its first QP that
        needs it, for the simulator)."""
        get_strategy(flock.strategy)
        Q = weight_matrix(flock.Q, 2 * dim)
        R = weight_matrix(flock.R, dim)
        Q_g = weight_matrix(flock.Q_g, 2 * dim) if flock.Q_g is not None else Q
        if safety is not None and safety.enabled and load_solver:
            safety_solver(safety.solver)
        goal = None
        if flock.destination is not None:
            velocity = flock.destination_velocity or (0.0,) * dim
            goal = np.array([*flock.destination, *velocity], dtype=float)
        return cls(
            dim=dim,
            strategy=flock.strategy,
            K=lqr_gain(Q, R, dim),
            K_g=lqr_gain(Q_g, R, dim),
            goal=goal,
            d=flock.d,
            c=flock.c,
            b=flock.b,
            aggregation=flock.aggregation,
            max_accel=flock.max_accel,
            safety=SafetyFilter.from_sections(safety, flock, dim, obstacles, altitudes)
            if safety is not None and safety.enabled else None,
            olfati_saber=olfati_saber or OlfatiSaberConfig(),
            spaced=spaced or SpacedConfig(),
            obstacles=Cylinders.of(obstacles),
        )


def flock_command(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                  valid: np.ndarray, margin: SlotMargin | None = None,
                  centroid: np.ndarray | None = None) -> np.ndarray:
    """Limited (and, with a safety filter, filtered) commands, m/s^2 in the swarm ENU frame.

    Parameters
    ----------
    own : (M, 2f) agent states ``[p; v]``.
    others : (M, Q, 2f) neighbour states, one row per slot.
    valid : (M, Q) which slots hold a neighbour.
    margin : for the safety filter, per slot, how far the true neighbour states may be
        from ``others`` (the live agent's states have an age, :mod:`.stale`); None: exact.
    centroid : (M, f) agreed centroid estimates (``spaced`` only,
        :mod:`swarm_bridge.flock.centroid`), or ``None``: each agent's own from its sight.
    """
    strategy = get_strategy(law.strategy)
    if centroid is None:
        nominal = strategy(law, own, others, valid)
    else:
        nominal = strategy(law, own, others, valid, centroid=centroid)
    command = saturate(nominal, law.max_accel)
    if law.safety is not None:
        command = law.safety(own, others, valid, command, margin)
    return command


def swarm_command(law: FlockLaw, states: np.ndarray,
                  centroid: np.ndarray | None = None) -> np.ndarray:
    """Commands (N, f) of a whole swarm whose agents all see each other's states (N, 2f)
    (``centroid`` (N, f) as in :func:`flock_command`)."""
    n = states.shape[0]
    others = np.broadcast_to(states[None, :, :], (n, n, states.shape[1]))
    valid = ~np.eye(n, dtype=bool)
    return flock_command(law, states, others, valid, centroid=centroid)


def agent_command(law: FlockLaw, own: np.ndarray, neighbours: np.ndarray,
                  margin: SlotMargin | None = None) -> np.ndarray:
    """Command (f,) of one agent with state ``own`` (2f,) and neighbour states (q, 2f),
    known up to ``margin`` ((q,) per neighbour, see :func:`flock_command`)."""
    neighbours = np.asarray(neighbours, dtype=float).reshape(-1, own.shape[0])
    valid = np.ones((1, neighbours.shape[0]), dtype=bool)
    if margin is not None:
        margin = margin.batch_of_one()
    return flock_command(law, own[None, :], neighbours[None, :, :], valid, margin)[0]
