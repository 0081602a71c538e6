"""``swarm-bridge bench law``: CPU per agent-tick of the flock command at M x Q shapes.

A worker computes the commands of its agents in one :func:`~swarm_bridge.flock.law.
flock_command` call: M agents (own states (M, 2f)) among Q neighbour slots each (M, Q,
2f); the numerical simulator makes one call with M = Q = N. This benchmark times that
call on synthetic states, its two halves separately: the law (the strategy and the
command limit) and the safety filter (constraints, the activity test and the QPs).

States: a triangular lattice at spacing d (``flock.d``) filling a disk of radius
``flock.b + 2 d`` round the origin, each position moved by up to ``--jitter`` d and each
velocity drawn uniform in a disk of ``--speed`` m/s, one draw per ``--draws``, seeded.
The M agents nearest the origin are the batch; each sees its Q nearest other agents
(all within the sight b when Q is at most the ~150 agents a disk of radius b holds at
12 m spacing), in a shuffled slot order (a live agent's neighbours come in arrival
order); fewer agents than Q leave the other slots empty.

Reported per shape: CPU microseconds per agent-tick (``time.process_time`` over the
calls, divided by the calls x M) of the law, of the filter and of both, the share of
agents whose nominal command needed the QP, and the filter's solver calls. CPU time,
not wall time: the machine is shared, the work of a call is not.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from swarm_bridge.config import load_config
from swarm_bridge.flock.geometry import saturate
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.flock.strategies import get_strategy


def register(kinds: argparse._SubParsersAction) -> None:
    parser = kinds.add_parser("law", help="CPU per agent-tick of the flock command, M x Q")
    parser.add_argument("--config", type=Path, default=Path("configs/spaced.toml"))
    parser.add_argument("--m", type=int, nargs="+", default=[1, 8], metavar="M",
                        help="agents per call")
    parser.add_argument("--q", type=int, nargs="+", default=[20, 50, 150], metavar="Q",
                        help="neighbour slots per agent")
    parser.add_argument("--draws", type=int, default=200, help="random states per shape")
    parser.add_argument("--jitter", type=float, default=0.15,
                        help="largest position jitter, share of d")
    parser.add_argument("--speed", type=float, default=2.0, help="largest speed, m/s")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/bench-law"))
    parser.set_defaults(func=run)


def lattice(d: float, radius: float) -> np.ndarray:
    """Points (P, 2) of the triangular lattice at spacing ``d`` within ``radius`` of the
    origin (m), one of them at the origin, nearest first."""
    rows = int(np.ceil(radius / (d * np.sqrt(3.0) / 2.0))) + 1
    cols = int(np.ceil(radius / d)) + 1
    i, j = np.meshgrid(np.arange(-cols, cols + 1), np.arange(-rows, rows + 1))
    points = np.stack([d * (i + 0.5 * (j % 2)), d * np.sqrt(3.0) / 2.0 * j], axis=-1)
    points = points.reshape(-1, 2)
    distance = np.hypot(points[:, 0], points[:, 1])
    keep = distance <= radius
    return points[keep][np.argsort(distance[keep], kind="stable")]


def draw_batch(rng: np.random.Generator, points: np.ndarray, dim: int, m: int, q: int,
               jitter: float, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """own (M, 2f), others (M, Q, 2f), valid (M, Q) for one draw (module doc); a 3-D
    flock's lattice is flat at height 0."""
    n = points.shape[0]
    positions = np.zeros((n, dim))
    positions[:, :2] = points + jitter * _disk(rng, n)
    velocities = np.zeros((n, dim))
    velocities[:, :2] = speed * _disk(rng, n)
    states = np.concatenate([positions, velocities], axis=1)
    own = states[:m]
    others = np.repeat(own[:, None, :], q, axis=1)
    valid = np.zeros((m, q), dtype=bool)
    for k in range(m):
        rest = np.delete(np.arange(n), k)
        gap = np.linalg.norm(positions[rest] - positions[k], axis=1)
        nearest = rest[np.argsort(gap, kind="stable")[:q]]
        nearest = rng.permutation(nearest)
        others[k, :nearest.size] = states[nearest]
        valid[k, :nearest.size] = True
    return own, others, valid


def _disk(rng: np.random.Generator, n: int) -> np.ndarray:
    """n points (n, 2) uniform in the unit disk."""
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    radius = np.sqrt(rng.uniform(0.0, 1.0, n))
    return np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)


def measure(law: FlockLaw, m: int, q: int, draws: int, jitter: float, speed: float,
            seed: int) -> dict[str, Any]:
    """CPU time of the law and of the filter over ``draws`` batches of shape M x Q."""
    rng = np.random.default_rng(seed)
    points = lattice(law.d, law.b + 2.0 * law.d)
    if points.shape[0] < m:
        raise SystemExit(f"bench law: M = {m} is more than the {points.shape[0]} agents "
                         "of the lattice")
    strategy = get_strategy(law.strategy)
    batches = [draw_batch(rng, points, law.dim, m, q, jitter * law.d, speed)
               for _ in range(draws)]
    law_cpu = filter_cpu = 0.0
    safety = law.safety
    solves_before = 0 if safety is None else safety.stats.solves
    modified_before = 0 if safety is None else safety.stats.modified
    for own, others, valid in batches:
        started = time.process_time()
        command = saturate(strategy(law, own, others, valid), law.max_accel)
        middle = time.process_time()
        if safety is not None:
            safety(own, others, valid, command)
        law_cpu += middle - started
        filter_cpu += time.process_time() - middle
    ticks = draws * m
    row: dict[str, Any] = {
        "m": m, "q": q, "draws": draws, "neighbours_mean": round(float(np.mean(
            [valid.sum(axis=1).mean() for _, _, valid in batches])), 1),
        "law_us": round(1e6 * law_cpu / ticks, 1),
        "filter_us": round(1e6 * filter_cpu / ticks, 1) if safety is not None else None,
        "total_us": round(1e6 * (law_cpu + filter_cpu) / ticks, 1)}
    if safety is not None:
        row["qp_share"] = round((safety.stats.modified - modified_before) / ticks, 3)
        row["solves"] = safety.stats.solves - solves_before
    return row


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    law = FlockLaw.from_sections(config.flock, config.swarm.dim, safety=config.safety,
                                 olfati_saber=config.olfati_saber, spaced=config.spaced,
                                 obstacles=config.obstacles, altitudes=config.altitude_bounds)
    rows = [measure(law, m, q, args.draws, args.jitter, args.speed, args.seed)
            for m in args.m for q in args.q]
    table = Table(title=f"bench law: {config.flock.strategy}, CPU us per agent-tick")
    for name in ("M", "Q", "neighbours", "law", "filter", "total", "QP share", "solves"):
        table.add_column(name, justify="right")
    for row in rows:
        table.add_row(str(row["m"]), str(row["q"]), f"{row['neighbours_mean']:g}",
                      f"{row['law_us']:.1f}", _cell(row["filter_us"]), f"{row['total_us']:.1f}",
                      _cell(row.get("qp_share")), _cell(row.get("solves")))
    Console().print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(
        {"config": str(args.config), "jitter": args.jitter, "speed": args.speed,
         "seed": args.seed, "rows": rows}, indent=1) + "\n")
    return 0


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"
