"""The flocking math, written once (DESIGN section 1).

The numerical simulator, the benchmarks and the live agent all call
:func:`swarm_bridge.flock.law.flock_command`. Every function works on a batch of M
agents, each with Q padded neighbour slots and a validity mask, so that one agent
(M = 1) and a whole simulated swarm (M = N, Q = N) run the same code.

Frame: the swarm ENU frame. A state row is ``[p; v]`` with p in metres and v in m/s,
f = 2 (planar, east/north) or f = 3 (east/north/up). Commands are accelerations in m/s^2.
"""

from swarm_bridge.flock.law import FlockLaw, agent_command, flock_command, swarm_command
from swarm_bridge.flock.lqr import double_integrator, lqr_gain

__all__ = [
    "FlockLaw",
    "agent_command",
    "double_integrator",
    "flock_command",
    "lqr_gain",
    "swarm_command",
]
