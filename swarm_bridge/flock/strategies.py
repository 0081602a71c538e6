"""Reference strategies, registered by name (``flock.strategy`` in the config).

A strategy maps a batch of agents and their neighbour slots to the nominal acceleration
command (m/s^2, swarm ENU frame) *before* the command limit. Register one with::

    @register("name")
    def name(law, own, others, valid) -> np.ndarray: ...

with ``own`` (M, 2f), ``others`` (M, Q, 2f), ``valid`` (M, Q) and a (M, f) result.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from swarm_bridge.flock.geometry import neighbour_geometry

if TYPE_CHECKING:
    from swarm_bridge.flock.law import FlockLaw

Strategy = Callable[["FlockLaw", np.ndarray, np.ndarray, np.ndarray], np.ndarray]

_REGISTRY: dict[str, Strategy] = {}


def register(name: str) -> Callable[[Strategy], Strategy]:
    """Decorator that registers a strategy under ``name``."""

    def wrap(fn: Strategy) -> Strategy:
        if name in _REGISTRY:
            raise ValueError(f"strategy {name!r} is registered twice")
        _REGISTRY[name] = fn
        return fn

    return wrap


def get_strategy(name: str) -> Strategy:
    """The strategy registered under ``name``; ``KeyError`` lists the known ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown strategy {name!r}; known: {', '.join(strategy_names())}") from None


def strategy_names() -> list[str]:
    """Names of every registered strategy, sorted."""
    return sorted(_REGISTRY)


def lqr_tracking(law: FlockLaw, own: np.ndarray, reference: np.ndarray,
                 has_reference: np.ndarray) -> np.ndarray:
    """``-K (x_i - r_i)`` where a reference exists, the brake ``-K [0; v_i]`` elsewhere,
    plus the navigation term ``-K_g (x_i - x_g)`` when a destination is set (eq. 26).

    Shapes: own and reference (M, 2f), has_reference (M,); returns (M, f) in m/s^2.
    """
    f = law.dim
    brake = np.concatenate([np.zeros_like(own[:, :f]), own[:, f:]], axis=1)
    error = np.where(has_reference[:, None], own - reference, brake)
    command = -error @ law.K.T
    if law.goal is not None:
        command = command - (own - law.goal) @ law.K_g.T
    return command


@register("average")
def average(law: FlockLaw, own: np.ndarray, others: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The paper's average strategy (Theorem 1 as reconstructed in DESIGN section 1).

    ``r_i = Ave_{j in S_i}(x_j - x_dij)`` with ``x_dij = [d n_ij; 0]`` and
    ``S_i = Gamma_i`` (distance < b) when aggregation is on, ``eta_i`` (< c) when off.
    """
    f = law.dim
    geo = neighbour_geometry(own, others, f)
    radius = law.b if law.aggregation else law.c
    member = valid & (geo.distance < radius)
    weight = member.astype(float)
    count = member.sum(axis=1)
    # sum_j (x_j - [d n_ij; 0]) as sum_j x_j - d [sum_j n_ij; 0], each over contiguous slots
    total = np.matmul(weight[:, None, :], others)[:, 0]
    total[:, :f] -= law.d * np.einsum("mq,mqf->mf", weight, geo.unit)
    reference = total / np.maximum(count, 1)[:, None]
    return lqr_tracking(law, own, reference, count > 0)


# The other strategies register themselves on import; kept last since they import ``register``.
from swarm_bridge.flock import olfati_saber as _olfati_saber  # noqa: E402, F401
from swarm_bridge.flock import spaced as _spaced  # noqa: E402, F401
