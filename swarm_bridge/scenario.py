"""Initial states of a run: drawn from the config's square with the seed, or read from CSV.

CSV contract (DESIGN section 6): header ``sysid,x,y,vx,vy`` (planar) or
``sysid,x,y,z,vx,vy,vz``, ENU metres and m/s in the swarm frame.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from swarm_bridge.config import Config
from swarm_bridge.flock.obstacles import Cylinders, clearance

PLANAR_HEADER = ("sysid", "x", "y", "vx", "vy")
SPATIAL_HEADER = ("sysid", "x", "y", "z", "vx", "vy", "vz")
MAX_DRAWS = 10_000
"""Rejection-sampling attempts per agent before giving up on ``scenario.min_spacing``."""


class ScenarioError(ValueError):
    """An initial-state file or draw that cannot be used; the message says why."""


def draw_initial(config: Config, seed: int | None = None,
                 sysid_base: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Positions uniform in ``scenario.square``^f (a 3-D flock's altitudes uniform in
    ``scenario.altitudes``, by default between the altitude bounds), zero velocity,
    sysids ``sysid_base .. sysid_base + N - 1``.

    A position closer than the safety distance Ds (``[safety]``, d / 2 by default,
    whether or not the filter is on) or ``scenario.min_spacing`` (m), whichever is
    larger, to an earlier one or to an obstacle's surface is redrawn, so that every run
    starts safe and the runs with and without the filter start from the same states.

    The draw is the swarm's, numbered from sysid 1: with ``sysid_base`` K the first K - 1
    positions are drawn (and dropped) for the vehicles numbered below K, so that the
    parts of a swarm flown by several ``sitl --join`` runs with one seed together are
    exactly the draw of the whole swarm, and keep its spacing.
    Returns ``sysids`` (N,) and ``states`` (N, 2f), ENU.
    """
    n, dim = config.swarm.n, config.swarm.dim
    total = sysid_base - 1 + n
    lo, hi = config.scenario.square
    spacing = max(config.scenario.min_spacing, config.safety.safety_distance(config.flock))
    rng = np.random.default_rng(config.swarm.seed if seed is None else seed)
    cylinders = Cylinders.of(config.obstacles)
    low, high = np.full(dim, lo), np.full(dim, hi)
    if dim == 3:
        low[2], high[2] = config.initial_altitudes
    positions = np.zeros((total, dim))
    for i in range(total):
        for _ in range(MAX_DRAWS):
            candidate = rng.uniform(low, high)
            if clearance(candidate[None, :], cylinders) < spacing:
                continue
            if i == 0 or np.min(np.linalg.norm(positions[:i] - candidate, axis=1)) >= spacing:
                positions[i] = candidate
                break
        else:
            raise ScenarioError(
                f"cannot place {total} agents {spacing} m apart (and from the obstacles) in "
                f"the square [{lo}, {hi}]^{dim}"
                + (f" (altitudes {low[2]:g}..{high[2]:g} m)" if dim == 3 else ""))
    states = np.concatenate([positions[total - n:], np.zeros((n, dim))], axis=1)
    return np.arange(sysid_base, sysid_base + n), states


def read_initial_csv(path: str | Path, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Read ``sysids`` (N,) and ``states`` (N, 2f) from an initial-state CSV."""
    header = PLANAR_HEADER if dim == 2 else SPATIAL_HEADER
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    if not rows or tuple(h.strip() for h in rows[0]) != header:
        raise ScenarioError(f"{path}: header must be {','.join(header)} for dim = {dim}")
    sysids: list[int] = []
    states: list[list[float]] = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise ScenarioError(f"{path}:{line}: expected {len(header)} columns, got {len(row)}")
        try:
            sysid = int(row[0])
            values = [float(v) for v in row[1:]]
        except ValueError:
            raise ScenarioError(f"{path}:{line}: not a number in {row}") from None
        if not 1 <= sysid <= 255:
            raise ScenarioError(f"{path}:{line}: sysid {sysid} outside 1..255")
        if sysid in sysids:
            raise ScenarioError(f"{path}:{line}: sysid {sysid} appears twice")
        if not all(math.isfinite(v) for v in values):
            raise ScenarioError(f"{path}:{line}: non-finite value in {row}")
        sysids.append(sysid)
        states.append(values)
    if not sysids:
        raise ScenarioError(f"{path}: no agents")
    return np.array(sysids), np.array(states, dtype=float)


def write_initial_csv(path: str | Path, sysids: np.ndarray, states: np.ndarray, dim: int) -> None:
    """Write the initial states (N, 2f) in the CSV contract."""
    header = PLANAR_HEADER if dim == 2 else SPATIAL_HEADER
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for sysid, state in zip(sysids, states, strict=True):
            writer.writerow([int(sysid), *(f"{v:.6f}" for v in state)])
