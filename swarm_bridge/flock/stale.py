"""What a neighbour state's age leaves unknown, as margins for the safety filter.

The live agent decides at time ``now`` from a neighbour state measured ``age`` s before,
its position advanced by its velocity over ``min(age, max_extrapolation)``
(:class:`~swarm_bridge.share.neighbours.NeighbourTable`), and from its own fix, measured
``own_age`` s before and advanced the same way. Every agent's acceleration is bounded by
``accel`` (the filter's bound a: every command of the swarm is filtered to it), so over
the combined age ``tau = age + own_age`` the true relative state can differ from the one
the filter is given by at most

- in position: ``a tau^2 / 2`` (each vehicle ``a t^2 / 2`` over its own age, and
  ``age^2 + own_age^2 <= tau^2``) plus the part of each age not extrapolated,
  ``|v| max(age - max_extrapolation, 0)``;
- in velocity: ``a tau``.

:class:`SlotMargin` holds those two bounds per neighbour slot, and
:meth:`SlotMargin.worst_case` gives the pairwise barrier of
:mod:`swarm_bridge.flock.safety` the worst relative state within them: the neighbour
nearer by the distance bound and closing faster by the speed bound, plus what the
distance bound can turn the line of sight (``|n_true - n| <= 2 M / |dp|``, times the
relative speed). The barrier ``h`` grows with the distance and with the opening speed,
so certifying that worst state certifies every state within the bounds (a robust barrier
on the estimation error). A fresh state costs little: at the 20 Hz tick's ages (0.05 s
each way) the margins are 0.025 m and 0.5 m/s; at 0.5 s, 0.63 m and 2.5 m/s.

The bound assumes that the agent's own command is renewed every tick. An agent starved
of CPU holds its command far longer, and there the wide margins of old states hurt: the
filter pushes hard (its QPs often infeasible, the fallback at the bound) and the pushes
are held. Measured in ``bench sitl capacity`` at N = 200 on two loaded cores, the margins
alone brought vehicles closer than without them; a brake for old neighbours
(``agent.old_neighbour_age``) is what kept them apart (README, "Safety under overload").
So the live agent passes margins only with ``agent.age_margin = true`` (states delayed on
the way rather than by a starved agent).

Frames and units: swarm ENU, m, m/s, m/s^2, s. The numerical simulator gives the filter
the true states (no margin); only the live agent passes one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SlotMargin:
    """How far each neighbour slot's true state may be from the one the filter is given.

    Attributes
    ----------
    distance : (M, Q) m, how much nearer than estimated the neighbour may be.
    speed : (M, Q) m/s, how much faster than estimated the pair may be closing.
    """

    distance: np.ndarray
    speed: np.ndarray

    def batch_of_one(self) -> SlotMargin:
        """One agent's margins (q,) as those of a batch of one (1, q)."""
        return SlotMargin(self.distance[None, :], self.speed[None, :])

    def worst_case(self, gap: np.ndarray, opening: np.ndarray, dv2: np.ndarray,
                   rho: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairwise barrier's inputs at the worst state within the margins.

        Parameters (all (M, Q)): ``gap`` the estimated ``|dp| - D`` (m), ``opening`` the
        estimated ``dp.dv / |dp|`` (m/s, negative when closing), ``dv2`` the estimated
        ``|dv|^2`` (m^2/s^2), ``rho`` the estimated distance ``|dp|`` (m, > 0).

        Returns ``(gap, opening, bend)``: the gap lowered by the distance bound, the
        opening speed by the speed bound and the line of sight's turn, and the barrier's
        curvature term ``|dv_t|^2 / |dp|`` (m/s^2) at its least: the tangential speed
        ``dv_t`` lowered by the same (never below 0), over the largest distance.
        """
        turn = 2.0 * self.distance * (np.sqrt(dv2) + self.speed) / rho
        slower = self.speed + turn
        tangential = np.maximum(np.sqrt(np.maximum(dv2 - opening**2, 0.0)) - slower, 0.0)
        return (gap - self.distance, opening - slower,
                tangential**2 / (rho + self.distance))


def age_margin(ages: np.ndarray, speeds: np.ndarray, own_age: float, own_speed: float,
               accel: float, max_extrapolation: float) -> SlotMargin:
    """The margins (module docstring) of neighbour states ``ages`` (q,) s old with speeds
    ``speeds`` (q,) m/s, seen from an own fix ``own_age`` s old at ``own_speed`` m/s, for
    the acceleration bound ``accel`` (m/s^2) and positions advanced over at most
    ``max_extrapolation`` s. Negative ages (a sender's clock ahead) count as 0."""
    age = np.maximum(ages, 0.0)
    own = max(own_age, 0.0)
    tau = age + own
    unpredicted = (speeds * np.maximum(age - max_extrapolation, 0.0)
                   + own_speed * max(own - max_extrapolation, 0.0))
    return SlotMargin(0.5 * accel * tau**2 + unpredicted, accel * tau)
