"""The numerical simulator: the flock law on ideal double integrators, no network.

RK4 at ``sim.dt`` (<= 0.01 s) of ``x' = [v; u(x)]`` with ``u = swarm_command(law, x)``
evaluated at every stage (DESIGN section 6), sampled at ``sim.sample_rate``. With the
safety filter on, the command (strategy, limit and per-agent QP) is computed once per
step and held (zero-order hold, as the live agent holds it between ticks), and the
double integrator is integrated exactly over the step: a QP is a sampled-data
controller, not a smooth right-hand side for RK4 stages.
Frame: swarm ENU; states (N, 2f) rows ``[p; v]`` in m and m/s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_bridge.config import Config
from swarm_bridge.flock.law import FlockLaw, swarm_command


@dataclass(frozen=True)
class SimResult:
    """A sampled trajectory: ``times`` (T,) s, ``states`` (T, N, 2f), ``sysids`` (N,)."""

    times: np.ndarray
    states: np.ndarray
    sysids: np.ndarray


def derivative(law: FlockLaw, states: np.ndarray) -> np.ndarray:
    """``[v; u]`` of every agent for states (N, 2f)."""
    return np.concatenate([states[:, law.dim:], swarm_command(law, states)], axis=1)


def rk4_step(law: FlockLaw, states: np.ndarray, dt: float) -> np.ndarray:
    """One classic Runge-Kutta step of length dt (s)."""
    k1 = derivative(law, states)
    k2 = derivative(law, states + 0.5 * dt * k1)
    k3 = derivative(law, states + 0.5 * dt * k2)
    k4 = derivative(law, states + dt * k3)
    return states + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def zoh_step(law: FlockLaw, states: np.ndarray, dt: float) -> np.ndarray:
    """One exact step of length dt (s) of the double integrator under a held command."""
    f = law.dim
    u = swarm_command(law, states)
    p, v = states[:, :f], states[:, f:]
    return np.concatenate([p + dt * v + 0.5 * dt * dt * u, v + dt * u], axis=1)


def simulate(config: Config, sysids: np.ndarray, initial: np.ndarray,
             progress: Callable[[float], None] | None = None,
             law: FlockLaw | None = None) -> SimResult:
    """Integrate the swarm from ``initial`` (N, 2f) for ``sim.duration`` seconds.

    ``progress``, if given, is called with the simulated time (s) at every sample.
    ``law``, if given, is used instead of one built from the config (so that a caller
    can read its safety filter's counters afterwards).
    """
    if law is None:
        law = FlockLaw.from_config(config)
    dim = config.swarm.dim
    if initial.ndim != 2 or initial.shape[1] != 2 * dim:
        raise ValueError(f"initial states must be (N, {2 * dim}); got {initial.shape}")
    dt = config.sim.dt
    steps = round(config.sim.duration / dt)
    every = max(1, round(1.0 / (config.sim.sample_rate * dt)))
    states = np.array(initial, dtype=float)
    times = [0.0]
    samples = [states.copy()]
    step_fn = zoh_step if law.safety is not None else rk4_step
    for step in range(1, steps + 1):
        states = step_fn(law, states, dt)
        if step % every == 0 or step == steps:
            times.append(step * dt)
            samples.append(states.copy())
            if progress is not None:
                progress(step * dt)
    return SimResult(np.array(times), np.stack(samples), np.asarray(sysids))
