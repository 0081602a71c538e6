"""The flocking math, written once (DESIGN section 1).

The numerical simulator, the benchmarks and the live agent all call
:func:`swarm_bridge.flock.law.flock_command`. Every function works on a batch of M
agents, each with Q padded neighbour slots and a validity mask, so that one agent
(M = 1) and a whole simulated swarm (M = N, Q = N) run the same code.

Frame: the swarm ENU frame. A state row is ``[p; v]`` with p in metres and v in m/s,
f = 2 (planar, east/north) or f = 3 (east/north/up). Commands are accelerations in m/s^2.

Modules: :mod:`.law` (:class:`~.law.FlockLaw` and the command entry points), :mod:`.lqr`,
:mod:`.strategies` (the registry and ``average``), :mod:`.olfati_saber`, :mod:`.spaced`,
:mod:`.safety` (the barrier-certificate filter), :mod:`.centroid` (agreed centroid
estimates for ``spaced``'s navigation), :mod:`.geometry`, and :mod:`.params` (the
``[flock]`` section; the others' sections live in their modules). This file imports none
of them, so that the config loader reads the sections without loading python-control,
scipy and the law.
"""
