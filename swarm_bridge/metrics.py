"""Flock metrics, one definition for tests, benchmarks and reports (DESIGN section 4).

Inputs are trajectories in the swarm ENU frame: ``times`` (T,) in seconds and ``states``
(T, N, 2f) with rows ``[p; v]`` (m, m/s). Only the first f coordinates count as the
flock's positions, so a planar flock's altitude does not enter.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from swarm_bridge.flock.geometry import pairwise_distances
from swarm_bridge.flock.obstacles import Cylinders, clearance
from swarm_bridge.flock.params import FlockConfig

VELOCITY_TOLERANCE = 0.1
"""m/s: velocity mismatch below which a flock counts as matched (convergence time)."""


@dataclass(frozen=True)
class Metrics:
    """The metrics of one run, as written to ``metrics.json`` (``None`` where not defined).

    ``obstacle_clearance``: the smallest distance (m) of any agent to any obstacle surface
    at any sample, negative inside one; ``None`` without obstacles. ``altitude_min`` and
    ``altitude_max``: the lowest and highest altitude (m, ENU up) of any agent at any
    sample of a 3-D flock; ``None`` for a planar one (its altitude is held apart).
    """

    n: int
    seed: int | None
    strategy: str
    duration: float
    components: int
    min_separation: float | None
    spacing_mean: float | None
    spacing_ratio: float | None
    velocity_mismatch: float
    convergence_time: float | None
    navigation_error: float | None
    obstacle_clearance: float | None = None
    altitude_min: float | None = None
    altitude_max: float | None = None

    def to_json(self) -> dict[str, object]:
        """A JSON-ready dict; non-finite floats become ``None``."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
        return out


def component_count(positions: np.ndarray, c: float) -> int:
    """Connected components of the graph with an edge where distance < c (m); (N, f) input."""
    n = positions.shape[0]
    if n <= 1:
        return n
    return int(_block_components((pairwise_distances(positions) < c)[None])[0])


def min_separation(positions: np.ndarray) -> float:
    """Smallest pairwise distance (m) of (N, f) positions; ``inf`` for fewer than two."""
    if positions.shape[0] < 2:
        return math.inf
    dist = pairwise_distances(positions)
    np.fill_diagonal(dist, np.inf)
    return float(dist.min())


def spacing_mean(positions: np.ndarray) -> float:
    """Mean over agents of the distance (m) to the nearest neighbour; ``nan`` for one agent."""
    if positions.shape[0] < 2:
        return math.nan
    dist = pairwise_distances(positions)
    np.fill_diagonal(dist, np.inf)
    return float(dist.min(axis=1).mean())


def velocity_mismatch(velocities: np.ndarray) -> float:
    """``max_i |v_i - mean(v)|`` in m/s of (N, f) velocities."""
    return float(np.linalg.norm(velocities - velocities.mean(axis=0), axis=1).max())


def convergence_time(times: np.ndarray, states: np.ndarray, dim: int, c: float,
                     tolerance: float = VELOCITY_TOLERANCE) -> float | None:
    """First time (s) after which components = 1 and velocity mismatch stays < tolerance.

    ``None`` when the condition does not hold at the last sample.
    """
    return _convergence(times, run_series(states, dim, c), tolerance)


def _convergence(times: np.ndarray, series: dict[str, np.ndarray],
                 tolerance: float) -> float | None:
    """:func:`convergence_time` from the per-sample ``series`` of :func:`run_series`."""
    ok = (series["components"] == 1) & (series["velocity_mismatch"] < tolerance)
    if not ok[-1]:
        return None
    failing = np.flatnonzero(~ok)
    first = 0 if failing.size == 0 else failing[-1] + 1
    return float(times[first])


SERIES_BATCH = 1 << 16
"""Pairwise distances held at once by :func:`run_series` (512 KiB of float64, about a
core's L2 cache): samples are measured in batches of about this many pairs."""


def below_threshold(c: float) -> float:
    """The smallest double t with ``sqrt(t) >= c`` (c >= 0): for every double s,
    ``sqrt(s) < c`` exactly when ``s < t`` (sqrt is correctly rounded, so monotone), so a
    distance is compared with c without taking its square root."""
    t = c * c
    while t > 0.0 and math.sqrt(np.nextafter(t, 0.0)) >= c:
        t = float(np.nextafter(t, 0.0))
    while math.sqrt(t) < c:
        t = float(np.nextafter(t, math.inf))
    return t


def _squared_distances(positions: np.ndarray) -> np.ndarray:
    """(B, N, N) squared distances of (B, N, k) positions, m^2: the squares that
    :func:`~swarm_bridge.flock.geometry.pairwise_distances` takes the root of, summed in
    its order."""
    square = None
    for k in range(positions.shape[-1]):
        diff = positions[..., :, None, k] - positions[..., None, :, k]
        diff *= diff
        square = diff if square is None else np.add(square, diff, out=square)
    return square


def run_series(states: np.ndarray, dim: int, c: float) -> dict[str, np.ndarray]:
    """Per-sample components, min separation (m), spacing (m) and velocity mismatch (m/s).

    ``states`` (T, N, 2f). The same numbers as :func:`component_count`,
    :func:`min_separation`, :func:`spacing_mean` and :func:`velocity_mismatch` sample by
    sample, computed a batch of samples at a time (one distance array per batch): the
    squared distances, compared with c by :func:`below_threshold` and with the square
    root taken of the nearest alone (the root of the smallest square is the smallest
    distance, sqrt being monotone).
    """
    count, n = states.shape[:2]
    velocities = states[..., dim:]
    series = {
        "components": np.full(count, n),
        "min_separation": np.full(count, math.inf),
        "spacing": np.full(count, math.nan),
        # velocity_mismatch's formula, every sample at once
        "velocity_mismatch": np.sqrt(np.add.reduce(np.square(
            velocities - velocities.mean(axis=1)[:, None, :]), axis=2)).max(axis=1),
    }
    if n < 2:
        return series
    batch = max(1, SERIES_BATCH // (n * n))
    diagonal = np.arange(n)
    threshold = below_threshold(c)
    for start in range(0, count, batch):
        part = slice(start, start + batch)
        square = _squared_distances(states[part, :, :dim])
        series["components"][part] = _block_components(square < threshold)
        square[:, diagonal, diagonal] = np.inf
        nearest = np.sqrt(square.min(axis=2))
        series["min_separation"][part] = nearest.min(axis=1)
        series["spacing"][part] = nearest.mean(axis=1)
    return series


def _block_components(adjacency: np.ndarray) -> np.ndarray:
    """Connected components of each of B graphs given as (B, N, N) symmetric adjacency
    with a true diagonal.

    A graph is connected when everything is reached from node 0, found for the whole
    batch at once by growing the reached set one hop per pass (a batched matrix-vector
    product); only the graphs that are not connected are counted, by
    :func:`_label_components`.
    """
    weights = adjacency.astype(float)
    reached = np.zeros(adjacency.shape[:2], dtype=bool)
    reached[:, 0] = True
    while True:
        grown = np.matmul(weights, reached[..., None].astype(float))[..., 0] > 0.0
        if np.array_equal(grown, reached):
            break
        reached = grown
    counts = np.ones(adjacency.shape[0], dtype=int)
    apart = np.flatnonzero(~reached.all(axis=1))
    if apart.size:
        counts[apart] = _label_components(adjacency[apart])
    return counts


def _label_components(adjacency: np.ndarray) -> np.ndarray:
    """Connected components of each of B graphs, (B, N, N) symmetric adjacency with a
    true diagonal: every node takes the smallest label among itself and its neighbours,
    then its label's label (pointer jumping: a chain's labels travel twice as far per
    pass), until nothing changes. A label is always a node of the same component and
    never grows, so each component ends with its smallest node's index, and the
    components are the nodes that kept their own label."""
    n = adjacency.shape[1]
    nodes = np.arange(n)
    labels = np.broadcast_to(nodes, adjacency.shape[:2])
    while True:
        smallest = np.where(adjacency, labels[:, None, :], n).min(axis=2)
        smallest = np.take_along_axis(smallest, smallest, axis=1)
        if np.array_equal(smallest, labels):
            return (labels == nodes).sum(axis=1)
        labels = smallest


def compute_metrics(times: np.ndarray, states: np.ndarray, *, dim: int, d: float, c: float,
                    destination: np.ndarray | None, strategy: str,
                    seed: int | None,
                    obstacles: tuple[tuple[float, float, float], ...] = (),
                    series: dict[str, np.ndarray] | None = None) -> Metrics:
    """All metrics of a run from its sampled trajectory (swarm ENU frame).

    Parameters
    ----------
    times : (T,) sample times, s, from the start of the run.
    states : (T, N, 2f) sampled states.
    dim : flock dimension f; ``d`` and ``c`` are the desired spacing and neighbourhood (m).
    destination : navigation destination (f,), m, or ``None`` without navigation.
    obstacles : vertical cylinders ``(east, north, radius)``, m.
    series : the trajectory's :func:`run_series`, if the caller already has it.
    """
    times = np.asarray(times, dtype=float)
    states = np.asarray(states, dtype=float)
    if states.ndim != 3 or states.shape[0] != times.shape[0] or states.shape[0] == 0:
        raise ValueError(f"states must be (T, N, 2f) with T = len(times); got {states.shape}")
    final = states[-1]
    n = final.shape[0]
    if series is None:
        series = run_series(states, dim, c)
    sep = float(series["min_separation"].min())
    spacing = spacing_mean(final[:, :dim])
    nav = None
    if destination is not None:
        centroid = final[:, :dim].mean(axis=0)
        nav = float(np.linalg.norm(centroid - np.asarray(destination, dtype=float)[:dim]))
    return Metrics(
        n=n,
        seed=seed,
        strategy=strategy,
        duration=float(times[-1] - times[0]),
        components=component_count(final[:, :dim], c),
        min_separation=None if math.isinf(sep) else sep,
        spacing_mean=None if math.isnan(spacing) else spacing,
        spacing_ratio=None if math.isnan(spacing) else spacing / d,
        velocity_mismatch=velocity_mismatch(final[:, dim:]),
        convergence_time=_convergence(times, series, VELOCITY_TOLERANCE),
        navigation_error=nav,
        obstacle_clearance=(clearance(states[..., :dim], Cylinders.of(obstacles))
                            if obstacles else None),
        altitude_min=float(states[..., 2].min()) if dim == 3 else None,
        altitude_max=float(states[..., 2].max()) if dim == 3 else None,
    )


def flock_metrics(flock: FlockConfig, dim: int, times: np.ndarray, states: np.ndarray,
                  seed: int | None,
                  obstacles: tuple[tuple[float, float, float], ...] = (),
                  series: dict[str, np.ndarray] | None = None) -> Metrics:
    """:func:`compute_metrics` with d, c, destination and strategy of ``[flock]`` for a flock
    of dimension ``dim`` among ``obstacles`` (``Config.obstacles``); ``states`` (T, N, 2f)
    in the swarm ENU frame; ``series`` its :func:`run_series` if already computed."""
    return compute_metrics(times, states, dim=dim, d=flock.d, c=flock.c,
                           destination=None if flock.destination is None
                           else np.asarray(flock.destination, dtype=float),
                           strategy=flock.strategy, seed=seed, obstacles=obstacles,
                           series=series)
