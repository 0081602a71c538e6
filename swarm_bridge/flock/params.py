"""The ``[flock]`` section: the control law of DESIGN section 1 and its parameters.

The rules that need other keys (d < c < b, weights sized by ``swarm.dim``, a known
strategy) are checked by the loader, :mod:`swarm_bridge.config`. Positions are in the
swarm ENU frame.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from msgspec import Meta

from swarm_bridge.section import Finite, Section, check, positive

Weight = Annotated[float | tuple[float | tuple[float, ...], ...],
                   check("a number, a diagonal list or a square matrix")]
"""A weight matrix given as a number (times I), a diagonal list, or a full matrix (rows)."""

Distance = Annotated[float, positive("a finite distance > 0")]


class FlockConfig(Section):
    """The control law: strategy, distances, command limit, LQR weights, navigation."""

    strategy: str = "average"  # reference strategy by name
    d: Distance = 12.0  # m: desired spacing (security distance)
    c: Distance = 30.0  # m: neighbourhood range, eta_i
    b: Distance = 80.0  # m: range of sight, Gamma_i
    aggregation: bool = True  # average over Gamma_i (true) or eta_i (false)
    max_accel: Annotated[float, Meta(gt=0.0, extra={"expected": "a limit > 0 (inf for none)"})] \
        = 5.0  # m/s^2: norm limit of the command; inf turns it off
    Q: Weight | None = None  # state weight (2f x 2f); default I
    R: Weight | None = None  # input weight (f x f); default I
    Q_g: Weight | None = None  # navigation state weight; default Q
    destination: tuple[Finite, ...] | None = None  # m: navigation destination p_g, ENU (f)
    destination_velocity: tuple[Finite, ...] | None = None  # m/s: v_g; default 0


def weight_matrix(spec: Weight | None, size: int) -> np.ndarray:
    """Expand a weight (number, diagonal list, or full matrix) to a size x size array.

    ``None`` gives the identity; a single value (``2``, ``[2]``, ``[[2]]``) times I.
    """
    if spec is None:
        return np.eye(size)
    arr = np.array(spec, dtype=float)
    if arr.size == 1:
        return float(arr.reshape(-1)[0]) * np.eye(size)
    if arr.ndim == 1:
        return np.diag(arr)
    return arr
