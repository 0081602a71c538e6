"""The classic baseline: Olfati-Saber's flocking algorithms 1 and 2 (IEEE TAC 51(3), 2006).

Notation of that paper (q position, p velocity; here ``own[:, :f]`` and ``own[:, f:]``):

- sigma-norm ``|z|_s = (sqrt(1 + eps |z|^2) - 1) / eps`` and its gradient
  ``sigma_eps(z) = z / sqrt(1 + eps |z|^2)`` (eq. 8-9), ``eps = 0.1``;
- bump ``rho_h(z)``: 1 on [0, h), ``(1 + cos(pi (z - h) / (1 - h))) / 2`` on [h, 1], 0 after
  (eq. 10), ``h = 0.2`` for the alpha agents (0.9 is the obstacle bump of the beta agents,
  which this product does not model);
- action ``phi(z) = ((a + b) sigma_1(z + c) + (a - b)) / 2``, ``sigma_1(z) = z / sqrt(1 + z^2)``,
  ``c = |a - b| / sqrt(4 a b)``, ``a = b = 5``; ``phi_alpha(z) = rho_h(z / r_a) phi(z - d_a)``
  with ``r_a = |r|_s``, ``d_a = |d|_s`` and ``r = 1.2 d`` (eq. 15-16);
- algorithm 1 (eq. 23): ``u_i = sum_{j in N_i} phi_alpha(|q_j - q_i|_s) n_ij
  + sum_{j in N_i} a_ij (p_j - p_i)``, ``N_i = {j : |q_j - q_i| < r}``,
  ``n_ij = sigma_eps(q_j - q_i)``, ``a_ij = rho_h(|q_j - q_i|_s / r_a)``;
- algorithm 2 (eq. 24) adds the gamma agent's navigational feedback
  ``-c1 (q_i - q_r) - c2 (p_i - p_r)`` toward the state ``[q_r; p_r]`` of the gamma agent.

Here the lattice distance d is ``flock.d`` (the paper's simulations use d = 7, we keep the
product's d so that all strategies aim at the same spacing), and the gamma agent is the
navigation destination ``flock.destination`` (with its velocity). Without a destination
(the aggregation scenario) there is no gamma agent and the strategy is algorithm 1,
which is known to fragment from scattered starts (the paper's Fig. 6 and our benchmark);
``olfati_saber.gamma_agent = "off"`` forces algorithm 1 even with a destination. The
paper leaves c1, c2 free; we use c1 = 0.2 1/s^2 and c2 = 2 sqrt(c1) (a critically damped
centroid). The command then goes through the product's command limit and safety filter,
like every strategy.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np

from swarm_bridge.flock.geometry import cosine_fade, neighbour_geometry
from swarm_bridge.flock.strategies import register
from swarm_bridge.section import FLOAT_MAX, Section, check, positive

if TYPE_CHECKING:
    from swarm_bridge.flock.law import FlockLaw

Positive = Annotated[float, positive()]


class OlfatiSaberConfig(Section):
    """The ``[olfati_saber]`` section: parameters of this strategy.

    The lattice distance is ``flock.d`` and the interaction range ``r = r_ratio d``;
    sigma-norm quantities (a, b) are in the paper's sigma-norm units. The rule a <= b is
    checked by the loader.
    """

    epsilon: Positive = 0.1  # 1/m: sigma-norm parameter
    a: Positive = 5.0  # m/s^2: action function phi: a
    b: Positive = 5.0  # m/s^2: action function phi: b (0 < a <= b)
    h: Annotated[float, check("0 <= h < 1", ge=0.0, lt=1.0)] = 0.2  # bump of phi_alpha
    # interaction range r / d (kappa)
    r_ratio: Annotated[float, check("a ratio > 1", gt=1.0, le=FLOAT_MAX)] = 1.2
    # destination: algorithm 2 when flock.destination is set; off: algorithm 1 always
    gamma_agent: Annotated[Literal["destination", "off"], check("destination or off")] \
        = "destination"
    c1: Positive = 0.2  # 1/s^2: gamma agent position gain
    c2: Positive = 0.894  # 1/s: gamma agent velocity gain


def sigma_norm(z: np.ndarray | float, eps: float) -> np.ndarray:
    """The sigma-norm of a scalar norm ``z = |x|`` (m): ``(sqrt(1 + eps z^2) - 1) / eps``."""
    z = np.asarray(z, dtype=float)
    return (np.sqrt(1.0 + eps * z * z) - 1.0) / eps


def bump(z: np.ndarray | float, h: float) -> np.ndarray:
    """The bump function ``rho_h``: 1 below h, a cosine down to 0 at 1, 0 beyond."""
    z = np.asarray(z, dtype=float)
    return cosine_fade((z - h) / (1.0 - h)) * (z >= 0.0)


def sigma_1(z: np.ndarray | float) -> np.ndarray:
    """``z / sqrt(1 + z^2)``."""
    z = np.asarray(z, dtype=float)
    return z / np.sqrt(1.0 + z * z)


def phi(z: np.ndarray | float, a: float, b: float) -> np.ndarray:
    """The uneven sigmoid ``((a + b) sigma_1(z + c) + (a - b)) / 2``, c = |a - b| / sqrt(4ab)."""
    c = abs(a - b) / math.sqrt(4.0 * a * b)
    return 0.5 * ((a + b) * sigma_1(np.asarray(z, dtype=float) + c) + (a - b))


def phi_alpha(z: np.ndarray | float, *, r_alpha: float, d_alpha: float, a: float, b: float,
              h: float) -> np.ndarray:
    """The action function ``rho_h(z / r_alpha) phi(z - d_alpha)`` of sigma-norm distances."""
    z = np.asarray(z, dtype=float)
    return bump(z / r_alpha, h) * phi(z - d_alpha, a, b)


@register("olfati-saber")
def olfati_saber(law: FlockLaw, own: np.ndarray, others: np.ndarray,
                 valid: np.ndarray) -> np.ndarray:
    """Olfati-Saber's algorithm 1, or 2 with the destination as gamma agent (module doc).

    Shapes: own (M, 2f), others (M, Q, 2f), valid (M, Q); returns (M, f) in m/s^2, ENU.
    """
    f = law.dim
    cfg = law.olfati_saber
    eps = cfg.epsilon
    r = cfg.r_ratio * law.d
    r_alpha = float(sigma_norm(r, eps))
    d_alpha = float(sigma_norm(law.d, eps))
    geo = neighbour_geometry(own, others, f)
    member = valid & (geo.distance < r)
    z = sigma_norm(geo.distance, eps)
    gradient = geo.offset / np.sqrt(1.0 + eps * geo.distance**2)[..., None]
    action = np.where(member, phi_alpha(z, r_alpha=r_alpha, d_alpha=d_alpha, a=cfg.a, b=cfg.b,
                                        h=cfg.h), 0.0)
    adjacency = np.where(member, bump(z / r_alpha, cfg.h), 0.0)
    velocity_diff = others[..., f:] - own[:, None, f:]
    command = (np.einsum("mq,mqf->mf", action, gradient)
               + np.einsum("mq,mqf->mf", adjacency, velocity_diff))
    if cfg.gamma_agent == "destination" and law.goal is not None:
        command = command - cfg.c1 * (own[:, :f] - law.goal[:f]) - cfg.c2 * (
            own[:, f:] - law.goal[f:])
    return command
