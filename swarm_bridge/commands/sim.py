"""``swarm-bridge sim``: the flock law on ideal double integrators, no network."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from swarm_bridge.commands.run_options import add_run_options, initial_states, run_overrides
from swarm_bridge.config import Config, load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.figure_process import FigureProcess
from swarm_bridge.heap import keep_freed_memory
from swarm_bridge.metrics import flock_metrics, run_series
from swarm_bridge.numsim import simulate
from swarm_bridge.report import (
    print_summary,
    spatial_states,
    write_metrics_json,
    write_trajectory_csv,
)
from swarm_bridge.rerun_log import write_recording
from swarm_bridge.scenario import ScenarioError, read_initial_csv, write_initial_csv


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("sim", help="simulate the flocking math alone (no network)",
                            description=__doc__)
    add_run_options(parser)
    parser.add_argument("--rerun", type=Path, metavar="FILE.rrd",
                        help="also write the run as a Rerun recording (rerun-sdk) to this file")
    parser.set_defaults(func=run)


def load_run_config(args: argparse.Namespace, extra: dict[str, Any] | None = None) -> Config:
    """The config with the flags (and ``extra`` overrides) applied; ``--initial`` sets N
    when ``--n`` is not given."""
    overrides = {**run_overrides(args), **(extra or {})}
    if args.initial is not None and args.n is None:
        probe = load_config(args.config, overrides)
        try:
            sysids, _ = read_initial_csv(args.initial, probe.swarm.dim)
        except ScenarioError as exc:
            raise ConfigError("command line", "--initial", "a valid initial-state CSV",
                              str(exc)) from None
        overrides["swarm.n"] = int(sysids.size)
    return load_config(args.config, overrides)


def run(args: argparse.Namespace) -> int:
    keep_freed_memory()  # the law's large temporaries reuse the heap (swarm_bridge.heap)
    config = load_run_config(args)
    try:
        sysids, initial = initial_states(config, args.initial)
    except ScenarioError as exc:
        raise ConfigError("command line", "--initial", "a valid initial-state CSV",
                          str(exc)) from None
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    dim, flock = config.swarm.dim, config.flock
    write_initial_csv(out / "initial.csv", sysids, initial, dim)

    # the figures' child imports matplotlib while the swarm is simulated and draws them
    # while the other outputs are written (swarm_bridge.figure_process)
    with FigureProcess() as figures:
        console = Console(stderr=True)
        started = time.perf_counter()
        with Progress(TextColumn("[bold]sim[/bold] {task.description}"), BarColumn(),
                      TextColumn("{task.completed:.1f}/{task.total:.0f} s"),
                      TimeElapsedColumn(), console=console, transient=True) as progress:
            task = progress.add_task(f"N = {sysids.size}, {flock.strategy}",
                                     total=config.sim.duration)
            result = simulate(config, sysids, initial,
                              progress=lambda t: progress.update(task, completed=t))
        wall = time.perf_counter() - started

        destination = None if flock.destination is None else list(flock.destination)
        n = result.states.shape[1]
        figures.draw("plot_snapshots", out / "snapshots.png", result.times, result.states,
                     c=flock.c, destination=destination, obstacles=config.obstacles,
                     title=f"{flock.strategy}: N = {n}, d = {flock.d:g} m, c = {flock.c:g} m")
        series = run_series(result.states, dim, flock.c)  # for the metrics and the plot
        figures.draw("plot_series", out / "series.png", result.times, result.states, dim=dim,
                     d=flock.d, c=flock.c, series=series)
        metrics = flock_metrics(flock, dim, result.times, result.states,
                                None if args.initial else config.swarm.seed, config.obstacles,
                                series=series)
        states6 = spatial_states(result.states, dim, config.swarm.altitude)
        write_trajectory_csv(out / "trajectory.csv", result.times, result.sysids, states6)
        if args.rerun is not None:
            write_recording(args.rerun, result.times, result.sysids, states6[..., :3],
                            states6[..., 3:], c=flock.c, obstacles=config.obstacles,
                            destination=None if flock.destination is None
                            else np.asarray(flock.destination, dtype=float))
        write_metrics_json(out / "metrics.json", metrics)
        figures.wait()
    print_summary(metrics, flock.d, f"sim ({wall:.1f} s wall)", out, Console())
    return 0
