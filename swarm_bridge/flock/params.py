"""The ``[flock]`` section (the control law of DESIGN section 1) and the ``[safety]`` section
(the filter of :mod:`.safety`, kept here so that reading it does not load scipy).

The rules that need other keys (d < c < b, weights sized by ``swarm.dim``, a known
strategy, Ds below d) are checked by the loader, :mod:`swarm_bridge.config`. Positions are
in the swarm ENU frame.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from msgspec import Meta

from swarm_bridge.section import Finite, Section, check, non_negative, positive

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


Radius = Annotated[float, positive("[east, north, radius > 0]")]


class SafetyConfig(Section):
    """The ``[safety]`` section: the filter applied after the command limit (issue 5).

    The rules against ``[flock]`` (0 <= Ds < d, margin < d - Ds, a finite bound) are
    checked by the loader, :mod:`swarm_bridge.config`.
    """

    enabled: bool = False  # apply the safety filter
    # m: safety distance Ds between agents; 0 means d / 2
    distance: Finite = 0.0
    # m/s^2: norm bound of the filtered command; 0 means flock.max_accel
    max_accel: Annotated[float, non_negative("a finite bound >= 0 (0: flock.max_accel)")] = 0.0
    # m/s: speed barrier |v| <= limit; inf turns it off
    speed_limit: Annotated[float, Meta(gt=0.0, extra={"expected": "a speed > 0 (inf for none)"})] \
        = math.inf
    gamma: Annotated[float, positive("a finite gain > 0")] = 0.01  # s/m^2: pair, geofence
    gamma_speed: Annotated[float, positive("a finite gain > 0")] = 1.0  # 1/s: speed barrier
    # m: ENU box [east_min, east_max, north_min, north_max]
    geofence_box: tuple[Finite, Finite, Finite, Finite] | None = None
    # m: ENU circle [east, north, radius]
    geofence_circle: tuple[Finite, Finite, Radius] | None = None
    # polygon sides of the inscribed acceleration bound
    sides: Annotated[int, check("an integer >= 4", ge=4)] = 16
    # braking the barriers assume, as a share of the bound's inscribed radius
    brake_ratio: Annotated[float, check("0 < ratio <= 1", gt=0.0, le=1.0)] = 0.5
    # m: extra distance the pairwise barriers keep beyond Ds (absorbs the control tick and
    # squeezed ticks)
    margin: Annotated[float, non_negative("0 <= margin < d - Ds")] = 0.25
    solver: str = "clarabel"  # QP solver: clarabel, or any qpsolvers name

    def safety_distance(self, flock: FlockConfig) -> float:
        """The safety distance Ds in m: ``distance``, or d / 2 where it is 0."""
        return self.distance or 0.5 * flock.d
