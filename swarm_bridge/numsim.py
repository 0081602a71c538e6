"""The numerical simulator: the flock law on ideal double integrators, no network.

Two ways to apply the law, both with the same :func:`swarm_command` (the flocking math
exists once, shared with the live agent and ``bench flock``), chosen by
``sim.integration``:

- ``hold`` (the default): the command (strategy, limit and, with the safety filter, the
  per-agent QP) is computed once per agent tick ``1 / agent.rate`` (20 Hz by default)
  and held until the next one, exactly as the live agent, a digital controller, holds
  its acceleration setpoint; the double integrator is integrated exactly under the held
  command (``p += v dt + a dt^2 / 2``, ``v += a dt``) at ``sim.dt``. One law evaluation
  per tick: at 20 Hz and dt = 0.01 s, 1/10 of RK4's four per step.
- ``rk4``: RK4 at ``sim.dt`` (<= 0.01 s) of the continuous law ``x' = [v; u(x)]`` with
  ``u`` evaluated at every stage (DESIGN section 6; the paper's continuous-time
  feedback). A QP is a sampled-data controller, not a smooth right-hand side for RK4
  stages, so ``hold`` is the method for the safety filter.

The LQR gains are designed in continuous time; held at 20 Hz they stay stable with a
wide margin (the closed-loop poles ``s^2 + 1.73 s + 1`` of Q = R = I, ``omega T =
0.05``; see docs/flock-benchmark.md). Trajectories are sampled at ``sim.sample_rate``.
Frame: swarm ENU; states (N, 2f) rows ``[p; v]`` in m and m/s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_bridge.config import Config
from swarm_bridge.flock.centroid import consensus_enabled, swarm_consensus_step
from swarm_bridge.flock.law import FlockLaw, swarm_command


@dataclass(frozen=True)
class SimResult:
    """A sampled trajectory: ``times`` (T,) s, ``states`` (T, N, 2f), ``sysids`` (N,)."""

    times: np.ndarray
    states: np.ndarray
    sysids: np.ndarray


def derivative(law: FlockLaw, states: np.ndarray,
               offsets: np.ndarray | None = None) -> np.ndarray:
    """``[v; u]`` of every agent for states (N, 2f); ``offsets`` (N, f), m: the agents'
    centroid estimates relative to their positions (:mod:`swarm_bridge.flock.centroid`),
    or ``None`` without consensus."""
    centroid = None if offsets is None else states[:, :law.dim] + offsets
    return np.concatenate([states[:, law.dim:], swarm_command(law, states, centroid)], axis=1)


def rk4_step(law: FlockLaw, states: np.ndarray, dt: float,
             offsets: np.ndarray | None = None) -> np.ndarray:
    """One classic Runge-Kutta step of length dt (s), the centroid offsets held."""
    k1 = derivative(law, states, offsets)
    k2 = derivative(law, states + 0.5 * dt * k1, offsets)
    k3 = derivative(law, states + 0.5 * dt * k2, offsets)
    k4 = derivative(law, states + dt * k3, offsets)
    return states + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def hold_step(states: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
    """Exact step of length dt (s) of double integrators (N, 2f) under held commands (N, f)."""
    f = command.shape[1]
    p, v = states[:, :f], states[:, f:]
    return np.concatenate([p + dt * v + 0.5 * dt * dt * command, v + dt * command], axis=1)


class HeldStep:
    """:func:`hold_step` written over ``states`` (N, 2f) in place, the command's two
    products computed once per hold: the same numbers, without new arrays at every step."""

    def __init__(self, states: np.ndarray, dim: int, dt: float) -> None:
        self.p, self.v, self.dt = states[:, :dim], states[:, dim:], dt
        self.scratch = np.empty_like(self.p)
        self.hold(np.zeros_like(self.p))

    def hold(self, command: np.ndarray) -> None:
        """Hold ``command`` (N, f), m/s^2, from the next step on."""
        self.dp = 0.5 * self.dt * self.dt * command  # hold_step's dt^2 a / 2 term
        self.dv = self.dt * command

    def step(self) -> None:
        """One step of length dt: ``p += dt v + dt^2 a / 2`` (in hold_step's order of
        additions), then ``v += dt a``."""
        np.multiply(self.dt, self.v, out=self.scratch)
        self.p += self.scratch
        self.p += self.dp
        self.v += self.dv


def simulate(config: Config, sysids: np.ndarray, initial: np.ndarray,
             progress: Callable[[float], None] | None = None,
             law: FlockLaw | None = None, sampled: bool | None = None) -> SimResult:
    """Integrate the swarm from ``initial`` (N, 2f) for ``sim.duration`` seconds.

    ``progress``, if given, is called with the simulated time (s) at every sample.
    ``law``, if given, is used instead of one built from the config (so that a caller
    can read its safety filter's counters afterwards). ``sampled`` chooses the
    agent-tick zero-order hold (True) or continuous RK4 (False); ``None`` follows
    ``sim.integration`` (module doc). With ``spaced.consensus_rate`` > 0 in navigation
    the agents' centroid estimates are mixed once per tick (hold) or per step (RK4).
    """
    if law is None:
        law = FlockLaw.from_sections(config.flock, config.swarm.dim, safety=config.safety,
                                     olfati_saber=config.olfati_saber, spaced=config.spaced,
                                     obstacles=config.obstacles,
                                     altitudes=config.altitude_bounds, load_solver=False)
    dim = config.swarm.dim
    if initial.ndim != 2 or initial.shape[1] != 2 * dim:
        raise ValueError(f"initial states must be (N, {2 * dim}); got {initial.shape}")
    if sampled is None:
        sampled = config.sim.integration == "hold"
    dt = config.sim.dt
    steps = round(config.sim.duration / dt)
    every = max(1, round(1.0 / (config.sim.sample_rate * dt)))
    tick = max(1, round(1.0 / (config.agent.rate * dt)))
    states = np.array(initial, dtype=float)
    times = [0.0]
    samples = [states.copy()]
    offsets = np.zeros((states.shape[0], dim)) if consensus_enabled(law) else None
    held = HeldStep(states, dim, dt)
    for step in range(1, steps + 1):
        if not sampled:
            if offsets is not None:
                offsets = swarm_consensus_step(law, states, offsets, dt)
            states = rk4_step(law, states, dt, offsets)
        else:
            if (step - 1) % tick == 0:
                if offsets is not None:
                    offsets = swarm_consensus_step(law, states, offsets, tick * dt)
                held.hold(swarm_command(law, states,
                                        None if offsets is None else states[:, :dim] + offsets))
            held.step()
        if step % every == 0 or step == steps:
            times.append(step * dt)
            samples.append(states.copy())
            if progress is not None:
                progress(step * dt)
    return SimResult(np.array(times), np.stack(samples), np.asarray(sysids))
