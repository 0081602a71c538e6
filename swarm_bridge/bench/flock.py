"""``swarm-bridge bench flock``: every strategy, with and without the safety filter.

Runs the matrix strategies x N x seeds x scenario x filter through the numerical
simulator (:func:`swarm_bridge.numsim.simulate`, the same flock code as the live agent)
and measures each run with :func:`swarm_bridge.metrics.compute_metrics` (DESIGN
section 4). Every run, filter on or off, is a sampled-data run at the agent's control
rate (``agent.rate``, 20 Hz: the command held between ticks, the double integrator
integrated exactly), so that on and off differ by the filter alone and the numbers are
those of the deployed agent.

Scenarios: ``aggregation`` (``configs/aggregation.toml``, the paper's Fig. 4),
``navigation`` (``configs/navigation.toml``, Fig. 5) and ``obstacles``
(``configs/obstacles.toml``: navigation to a destination behind two cylinders) and
``3d`` (``configs/spaced-3d.toml``: aggregation of a 3-D flock between its altitude
bounds), with the strategy, N, seed, duration and ``safety.enabled`` overridden (``both`` is
aggregation and navigation); the filter's parameters are the
``[safety]`` defaults (safety distance d / 2). Seeds are 1..``--seeds``.

Writes ``OUT/results.json`` (one row per run) and ``OUT/summary.md`` (one line per
scenario, filter, strategy and N, and the filter cost per agent per tick with 20
neighbours, measured by :func:`filter_cost`).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import statistics
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from swarm_bridge.config import load_config
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.flock.strategies import strategy_names
from swarm_bridge.metrics import flock_metrics
from swarm_bridge.numsim import simulate
from swarm_bridge.scenario import draw_initial

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
SCENARIOS: dict[str, str] = {"aggregation": "aggregation.toml", "navigation": "navigation.toml",
                             "obstacles": "obstacles.toml", "3d": "spaced-3d.toml"}
DEFAULT_N = (10, 20, 50, 100)
COST_NEIGHBOURS = 20
"""Neighbours of the agent in the filter-cost micro-benchmark."""


def register(kinds: argparse._SubParsersAction) -> None:
    parser = kinds.add_parser("flock", help="strategies x N x seeds, filter on and off",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--strategies", nargs="+", default=None, metavar="NAME",
                        help="strategies to run (default: every registered one)")
    parser.add_argument("--n", type=int, nargs="+", default=list(DEFAULT_N),
                        help="swarm sizes (default 10 20 50 100)")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 1..SEEDS per cell")
    parser.add_argument("--large-seeds", type=int, default=None, metavar="K",
                        help="seeds 1..K for N >= 100 (default: --seeds), to fit a budget")
    parser.add_argument("--scenario",
                        choices=("aggregation", "navigation", "obstacles", "3d", "both"),
                        default="both", help="both: aggregation and navigation")
    parser.add_argument("--filter", choices=("on", "off", "both"), default="both",
                        help="safety filter (safety.enabled)")
    parser.add_argument("--duration", type=float, default=60.0, help="s per run")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="worker processes (default: the cores)")
    parser.add_argument("--config-dir", type=Path, default=CONFIG_DIR,
                        help="where aggregation.toml and navigation.toml are")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-flock"))
    parser.set_defaults(func=run)


def run_matrix(strategies: Sequence[str], sizes: Sequence[int], seeds: int,
               scenarios: Sequence[str], filters: Sequence[bool],
               duration: float, config_dir: Path,
               large_seeds: int | None = None) -> list[dict[str, Any]]:
    """Every run of the matrix as a task dict, the largest swarms first (load balance).

    ``large_seeds``, if given, is the number of seeds for N >= 100.
    """
    def seeds_for(n: int) -> int:
        return large_seeds if large_seeds is not None and n >= 100 else seeds

    return [
        {"strategy": s, "n": n, "seed": seed, "scenario": sc, "filter": f,
         "duration": duration, "config": str(config_dir / SCENARIOS[sc])}
        for n in sorted(sizes, reverse=True) for s in strategies for sc in scenarios
        for f in filters for seed in range(1, seeds_for(n) + 1)
    ]


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """One simulated run: the metrics of DESIGN section 4, the filter's counters, the cost.

    ``task`` holds strategy, n, seed, scenario, filter (bool), duration (s) and config.
    """
    config = load_config(task["config"], {
        "swarm.n": task["n"], "swarm.seed": task["seed"], "flock.strategy": task["strategy"],
        "safety.enabled": task["filter"], "sim.duration": task["duration"]})
    law = FlockLaw.from_sections(config.flock, config.swarm.dim, safety=config.safety,
                                 olfati_saber=config.olfati_saber, spaced=config.spaced,
                                 obstacles=config.obstacles,
                                 altitudes=config.altitude_bounds)
    sysids, initial = draw_initial(config)
    started = time.perf_counter()
    result = simulate(config, sysids, initial, law=law, sampled=True)
    wall = time.perf_counter() - started
    flock = config.flock
    metrics = flock_metrics(flock, config.swarm.dim, result.times, result.states, task["seed"],
                            config.obstacles)
    row: dict[str, Any] = {"scenario": task["scenario"], "filter": task["filter"],
                           **metrics.to_json(),
                           "safety_distance": config.safety.safety_distance(flock),
                           "wall_s": round(wall, 3),
                           "ticks_per_agent": round(task["duration"] * config.agent.rate)}
    if law.safety is not None:
        stats = law.safety.stats
        row["filter_stats"] = stats.as_dict()
        row["filter_us_per_agent_tick"] = 1e6 * stats.seconds / max(stats.agent_ticks, 1)
        row["filter_us_per_solved_agent"] = (1e6 * stats.solve_seconds
                                             / max(stats.modified, 1))
    return row


def filter_cost(neighbours: int = COST_NEIGHBOURS, trials: int = 300,
                seed: int = 0) -> dict[str, float]:
    """Wall time (us) of one agent's filter call (M = 1, as the live agent calls it).

    The agent sits among ``neighbours`` others, 0.6 d to 2 d away (d = 12 m) and moving at
    up to 3 m/s, nominal command 5 m/s^2 toward a random neighbour. Reported: the median
    and p99 over the calls that needed the QP, and the median of those that did not.
    """
    config = load_config(None, {"safety.enabled": True})
    law = FlockLaw.from_sections(config.flock, config.swarm.dim, safety=config.safety,
                                 olfati_saber=config.olfati_saber, spaced=config.spaced)
    safety = law.safety
    assert safety is not None
    rng = np.random.default_rng(seed)
    d = config.flock.d
    solved: list[float] = []
    passed: list[float] = []
    for _ in range(trials):
        angle = rng.uniform(0.0, 2.0 * np.pi, neighbours)
        radius = rng.uniform(0.6 * d, 2.0 * d, neighbours)
        pos = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        vel = rng.uniform(-3.0, 3.0, (neighbours, 2))
        others = np.concatenate([pos, vel], axis=1)[None]
        own = np.array([[0.0, 0.0, *rng.uniform(-3.0, 3.0, 2)]])
        target = pos[rng.integers(neighbours)]
        nominal = 5.0 * target / np.linalg.norm(target)
        valid = np.ones((1, neighbours), dtype=bool)
        before = safety.stats.modified
        t0 = time.perf_counter()
        safety(own, others, valid, nominal[None])
        elapsed = 1e6 * (time.perf_counter() - t0)
        (solved if safety.stats.modified > before else passed).append(elapsed)
    out = {"neighbours": neighbours, "calls": trials, "qp_calls": len(solved)}
    if solved:
        out["qp_us_p50"] = round(float(np.percentile(solved, 50)), 1)
        out["qp_us_p99"] = round(float(np.percentile(solved, 99)), 1)
    if passed:
        out["untouched_us_p50"] = round(float(np.percentile(passed, 50)), 1)
    return out


def _fmt(value: float | None, spec: str = ".2f") -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else \
        format(value, spec)


def _median(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return statistics.median(kept) if kept else None


def summarize(rows: Sequence[dict[str, Any]], cost: dict[str, float] | None,
              command: str) -> str:
    """The markdown summary: one line per scenario, filter, strategy and N."""
    lines = ["# Flock benchmark", "", "Made with:", "", "```sh", command, "```", ""]
    lines += [
        "One line per scenario, filter, strategy and N; seeds 1..K (the runs column). "
        "Metrics of DESIGN section 4 at the end of each run: fragmented = runs that end "
        "with more than one component (distance < c); min separation = smallest pairwise "
        "distance at any 20 Hz sample (m), min and median over the runs; spacing ratio = "
        "mean nearest-neighbour distance / d, median [min, max]; velocity mismatch "
        "max_i |v_i - mean v| (m/s), median and max; convergence time median (s) and how "
        "many runs did not converge; navigation error |centroid - p_g| (m), median; "
        "obstacle clearance = smallest distance of any agent to an obstacle surface (m), "
        "min over the runs; altitudes = lowest and highest altitude of any agent (m, 3-D "
        "flocks), over the runs; below Ds = runs whose min separation fell below the "
        "safety distance Ds; the "
        "filter's share of agent ticks that needed the QP, infeasible ticks (fallback), "
        "and its mean cost per agent per tick (us).", ""]
    header = ("| strategy | N | runs | fragmented | min sep min / median (m) | below Ds | "
              "spacing ratio median [range] | vel. mismatch median / max (m/s) | "
              "convergence median (s) [not conv.] | nav. error median (m) | "
              "obstacle clearance (m) | altitudes (m) | "
              "QP share | infeasible | filter us/agent/tick |")
    rule = "|" + "---|" * (header.count("|") - 1)
    keys = sorted({(r["scenario"], r["filter"]) for r in rows},
                  key=lambda k: (k[0], not k[1]))
    for scenario, filt in keys:
        lines += [f"## {scenario}, filter {'on' if filt else 'off'}", "", header, rule]
        cell_rows = [r for r in rows if r["scenario"] == scenario and r["filter"] == filt]
        for strategy in sorted({r["strategy"] for r in cell_rows}):
            for n in sorted({r["n"] for r in cell_rows if r["strategy"] == strategy}):
                group = [r for r in cell_rows if r["strategy"] == strategy and r["n"] == n]
                lines.append(_summary_line(strategy, n, group))
        lines.append("")
    if cost is not None:
        lines += ["## Filter cost", "",
                  f"One agent's filter call (M = 1, as the live agent calls it) with "
                  f"{cost['neighbours']} neighbours, {cost['calls']} random crowded states, "
                  f"{cost['qp_calls']} of which needed the QP: "
                  f"QP p50 {_fmt(cost.get('qp_us_p50'), '.0f')} us, "
                  f"p99 {_fmt(cost.get('qp_us_p99'), '.0f')} us; "
                  f"untouched (no constraint active) p50 "
                  f"{_fmt(cost.get('untouched_us_p50'), '.0f')} us.", ""]
    return "\n".join(lines)


def _summary_line(strategy: str, n: int, group: Sequence[dict[str, Any]]) -> str:
    seps = [r["min_separation"] for r in group if r["min_separation"] is not None]
    ratios = [r["spacing_ratio"] for r in group if r["spacing_ratio"] is not None]
    mism = [r["velocity_mismatch"] for r in group]
    conv = [r["convergence_time"] for r in group]
    nav = [r["navigation_error"] for r in group]
    clear = [r["obstacle_clearance"] for r in group if r.get("obstacle_clearance") is not None]
    low = [r["altitude_min"] for r in group if r.get("altitude_min") is not None]
    high = [r["altitude_max"] for r in group if r.get("altitude_max") is not None]
    altitudes = f"{min(low):.1f} to {max(high):.1f}" if low and high else "-"
    fragmented = sum(r["components"] > 1 for r in group)
    below = sum(r["min_separation"] is not None and r["min_separation"] < r["safety_distance"]
                for r in group)
    stats = [r["filter_stats"] for r in group if "filter_stats" in r]
    if stats:
        ticks = sum(s["agent_ticks"] for s in stats)
        share = _fmt(sum(s["modified"] for s in stats) / max(ticks, 1), ".3f")
        infeasible = str(sum(s["infeasible"] for s in stats))
        cost = _fmt(1e6 * sum(s["seconds"] for s in stats) / max(ticks, 1), ".0f")
    else:
        share = infeasible = cost = "-"
    not_conv = sum(c is None for c in conv)
    return (f"| {strategy} | {n} | {len(group)} | {fragmented} / {len(group)} | "
            f"{_fmt(min(seps) if seps else None)} / {_fmt(_median(seps))} | {below} | "
            f"{_fmt(_median(ratios), '.3f')} [{_fmt(min(ratios) if ratios else None, '.3f')}, "
            f"{_fmt(max(ratios) if ratios else None, '.3f')}] | "
            f"{_fmt(_median(mism), '.3f')} / {_fmt(max(mism), '.3f')} | "
            f"{_fmt(_median(conv), '.1f')} [{not_conv}] | {_fmt(_median(nav))} | "
            f"{_fmt(min(clear) if clear else None)} | {altitudes} | "
            f"{share} | {infeasible} | {cost} |")


def run(args: argparse.Namespace) -> int:
    console = Console(stderr=True)
    strategies = args.strategies or strategy_names()
    unknown = sorted(set(strategies) - set(strategy_names()))
    if unknown:
        raise SystemExit(f"bench flock: unknown strategies {unknown}; "
                         f"known: {', '.join(strategy_names())}")
    scenarios = ["aggregation", "navigation"] if args.scenario == "both" else [args.scenario]
    filters = {"on": [True], "off": [False], "both": [True, False]}[args.filter]
    tasks = run_matrix(strategies, args.n, args.seeds, scenarios, filters, args.duration,
                       args.config_dir, args.large_seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    started = time.perf_counter()
    jobs = max(1, min(args.jobs, len(tasks)))
    with Progress(TextColumn("[bold]bench flock[/bold]"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=console) as progress:
        bar = progress.add_task("", total=len(tasks))
        if jobs == 1:
            results: Iterable[dict[str, Any]] = map(run_one, tasks)
            pool = None
        else:
            pool = multiprocessing.get_context("fork").Pool(jobs)
            results = pool.imap_unordered(run_one, tasks)
        try:
            for row in results:
                rows.append(row)
                progress.update(bar, advance=1,
                                description=f"{row['strategy']} N = {row['n']} "
                                            f"{row['scenario']} seed {row['seed']}")
        finally:
            if pool is not None:
                pool.close()
                pool.join()
    wall = time.perf_counter() - started
    rows.sort(key=lambda r: (r["scenario"], not r["filter"], r["strategy"], r["n"], r["seed"]))
    cost = filter_cost()
    (args.out / "results.json").write_text(json.dumps(
        {"wall_s": round(wall, 1), "jobs": jobs, "filter_cost": cost, "runs": rows},
        indent=1) + "\n")
    command = "swarm-bridge bench flock " + " ".join(_argv(args))
    summary = summarize(rows, cost, command)
    summary += f"\n{len(rows)} runs in {wall / 60.0:.1f} min wall with {jobs} processes.\n"
    (args.out / "summary.md").write_text(summary)
    console.print(f"bench flock: {len(rows)} runs in {wall:.0f} s; wrote "
                  f"{args.out / 'results.json'} and {args.out / 'summary.md'}")
    return 0


def _argv(args: argparse.Namespace) -> list[str]:
    """The options of this run, spelled as on the command line."""
    out = []
    if args.strategies:
        out += ["--strategies", *args.strategies]
    out += ["--n", *map(str, args.n), "--seeds", str(args.seeds)]
    if args.large_seeds is not None:
        out += ["--large-seeds", str(args.large_seeds)]
    out += ["--scenario", args.scenario,
            "--filter", args.filter, "--duration", f"{args.duration:g}", "--out", str(args.out)]
    return out
