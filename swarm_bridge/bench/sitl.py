"""``swarm-bridge bench sitl``: fidelity of the SITL swarm against the numerical simulator,
and its capacity on this machine.

- ``fidelity``: ``sitl`` and ``sim`` from the same initial states: the RMS difference of
  the final horizontal positions (m, swarm ENU) against the continuous simulator and
  against the simulator that holds each command for one agent tick; the same with each
  run's centroid removed (the flock's shape: the law leaves the common drift of the flock
  undamped, so any lag moves the whole flock without changing its shape); all metrics.
  ``--vehicle-param NAME=VALUE`` sets simulated-vehicle parameters (``SIM_DRAG=0``,
  ``SIM_ACC_TC=0.02`` make the vehicle close to the paper's double integrator).
- ``capacity``: ``sitl`` at each N; the share of control ticks on time at the agents' rate,
  p50/p99 age of neighbour states at decision time, CPU per vehicle, the launch time (s
  from starting the run to every vehicle airborne and ``start`` sent), the 1-minute
  load average at the end of each run (the machine may be shared) and the share of the
  machine's CPU time stolen by the virtual machine's host over the run
  (:mod:`.host_cpu`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from rich.console import Console
from rich.table import Table

from swarm_bridge.bench.host_cpu import read_cpu_times, shares_between
from swarm_bridge.config import Config, load_config
from swarm_bridge.metrics import flock_metrics
from swarm_bridge.numsim import simulate
from swarm_bridge.scenario import draw_initial, write_initial_csv
from swarm_bridge.sitl.run import SitlRun

ON_TIME_GOAL = 0.95
"""Share of control ticks on time that counts as keeping up."""


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("sitl", help="SITL fidelity against sim, and capacity by N")
    parser.add_argument("mode", choices=("fidelity", "capacity"))
    parser.add_argument("--config", type=Path, default=Path("configs/aggregation.toml"))
    parser.add_argument("--n", type=int, nargs="+", default=None,
                        help="swarm sizes (fidelity: the first; capacity: default 10 20 30 50)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--duration", type=float, default=60.0, help="s of flocking per run")
    parser.add_argument("--flavour", choices=("ardupilot", "px4", "mixed"), default="ardupilot")
    parser.add_argument("--workers", type=int, default=0, help="worker processes (0 = cores)")
    parser.add_argument("--rate", type=float, default=None, help="agent control rate, Hz")
    parser.add_argument("--vehicle-param", action="append", default=None, metavar="NAME=VALUE",
                        help="simulated-vehicle parameter (repeatable), e.g. SIM_DRAG=0")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-sitl"))
    parser.set_defaults(func=run)


def _overrides(args: argparse.Namespace, n: int) -> dict[str, Any]:
    return {"swarm.n": n, "swarm.seed": args.seed, "sim.duration": args.duration,
            "sitl.flavour": args.flavour, "sitl.workers": args.workers,
            "agent.rate": args.rate, "sitl.vehicle_params": args.vehicle_param}


def _sitl(args: argparse.Namespace, config: Config, overrides: dict[str, Any],
          sysids: np.ndarray, initial: np.ndarray, out: Path, console: Console) -> Any:
    return SitlRun(config, args.config, overrides, sysids, initial, out, seed=args.seed,
                   console=console, live=False).run()


def fidelity(args: argparse.Namespace, console: Console) -> dict[str, Any]:
    """Differences (m) of final horizontal positions, sitl against sim, same start.

    Two simulator runs: ``sim`` (continuous RK4, the contract of DESIGN section 6) and
    ``sim_sampled`` (the command held for one agent tick, as the live agent holds it).
    """
    n = (args.n or [10])[0]
    overrides = _overrides(args, n)
    config = load_config(args.config, overrides)
    sysids, initial = draw_initial(config)
    out = args.out / f"fidelity-n{n}"
    out.mkdir(parents=True, exist_ok=True)
    write_initial_csv(out / "initial.csv", sysids, initial, config.swarm.dim)
    dim = config.swarm.dim
    sims = {"sim": simulate(config, sysids, initial, sampled=False),
            "sim_sampled": simulate(config, sysids, initial, sampled=True)}
    metrics = {name: flock_metrics(config.flock, dim, run.times, run.states, args.seed).to_json()
               for name, run in sims.items()}
    sitl = _sitl(args, config, overrides, sysids, initial, out / "sitl", console)
    metrics["sitl"] = sitl.metrics.to_json()
    finals = {name: run.states[-1, :, :dim] for name, run in sims.items()}
    finals["sitl"] = sitl.recording.states[-1, :, :dim]
    pairs = {"sitl-sim": ("sitl", "sim"), "sitl-sim_sampled": ("sitl", "sim_sampled"),
             "sim_sampled-sim": ("sim_sampled", "sim")}
    differences = {key: _final_difference(finals[a], finals[b]) for key, (a, b) in pairs.items()}
    result = {"n": n, "duration": args.duration, "flavour": args.flavour,
              "rate_hz": config.agent.rate, "vehicle_params": list(config.sitl.vehicle_params),
              "rms_final_position_m": differences["sitl-sim"]["rms_m"],
              "differences": differences, "metrics": metrics, "sitl_capacity": sitl.capacity}
    table = Table(title=f"fidelity: sitl vs sim, N = {n}, {args.duration:g} s")
    table.add_column("metric")
    for name in metrics:
        table.add_column(name, justify="right")
    for key in ("components", "min_separation", "spacing_ratio", "velocity_mismatch",
                "convergence_time", "navigation_error"):
        table.add_row(key, *(_fmt(m[key]) for m in metrics.values()))
    console.print(table)
    diffs = Table(title="final horizontal positions")
    for col in ("runs", "RMS", "max", "shape RMS (centroids removed)", "centroids apart"):
        diffs.add_column(col, justify="right")
    for key, d in differences.items():
        diffs.add_row(key, *(f"{d[k]:.3f} m" for k in ("rms_m", "max_m", "shape_rms_m",
                                                          "centroid_m")))
    console.print(diffs)
    return result


def _final_difference(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """RMS, max, shape RMS (each run's centroid removed) and centroid distance, m."""
    diff = a - b
    return {"rms_m": _rms(diff), "max_m": float(np.max(np.linalg.norm(diff, axis=1))),
            "shape_rms_m": _rms(diff - diff.mean(axis=0)),
            "centroid_m": float(np.linalg.norm(diff.mean(axis=0)))}


def capacity(args: argparse.Namespace, console: Console) -> dict[str, Any]:
    """On-time ticks, neighbour-state ages and CPU per vehicle for each N."""
    rows = []
    for n in args.n or [10, 20, 30, 50]:
        overrides = _overrides(args, n)
        config = load_config(args.config, overrides)
        sysids, initial = draw_initial(config)
        before = read_cpu_times()
        result = _sitl(args, config, overrides, sysids, initial, args.out / f"capacity-n{n}",
                       console)
        shares = shares_between(before, read_cpu_times())
        rows.append({**result.capacity, "metrics": result.metrics.to_json(),
                     "load_average": os.getloadavg()[0],
                     "machine_cpu": None if shares is None else msgspec.to_builtins(shares)})
        console.print(f"N = {n}: on time {_pct(result.capacity['on_time_fraction'])}")
    table = Table(title=f"sitl capacity ({args.flavour}, {args.duration:g} s per run)")
    for col in ("N", "on time", "late + missed / ticks", "nbr age p50", "nbr age p99",
                "agent CPU/veh", "vehicle CPU/veh", "components", "launch", "load", "steal"):
        table.add_column(col, justify="right")
    for row in rows:
        table.add_row(str(row["n"]), _pct(row["on_time_fraction"]),
                      f"{row['late_ticks']} + {row['missed_ticks']} / {row['ticks']}",
                      _ms(row["neighbour_age_p50_s"]), _ms(row["neighbour_age_p99_s"]),
                      _pct(row["agent_cpu_per_vehicle"]), _pct(row["vehicle_cpu_per_vehicle"]),
                      str(row["metrics"]["components"]),
                      "n/a" if row.get("launch_s") is None else f"{row['launch_s']:.1f} s",
                      f"{row['load_average']:.1f}",
                      "n/a" if row["machine_cpu"] is None else _pct(row["machine_cpu"]["steal"]))
    console.print(table)
    keeping = [r["n"] for r in rows
               if r["on_time_fraction"] is not None and r["on_time_fraction"] >= ON_TIME_GOAL]
    console.print(f"largest N with >= {100 * ON_TIME_GOAL:.0f} % of ticks on time: "
                  f"{max(keeping) if keeping else 'none'}")
    return {"runs": rows, "largest_n_on_time": max(keeping) if keeping else None}


def _rms(diff: np.ndarray) -> float:
    """RMS over agents of the norm of per-agent differences (N, f), m."""
    return float(np.sqrt(np.mean(np.sum(diff ** 2, axis=1))))


def _fmt(value: Any) -> str:
    if value is None:
        return "n/a"
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def _pct(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{100 * value:.1f} %"


def _ms(value: float | None) -> str:
    return "n/a" if value is None else f"{1000 * value:.0f} ms"


def run(args: argparse.Namespace) -> int:
    console = Console()
    args.out.mkdir(parents=True, exist_ok=True)
    result = fidelity(args, console) if args.mode == "fidelity" else capacity(args, console)
    path = args.out / f"{args.mode}.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    console.print(f"results in {path}")
    return 0
