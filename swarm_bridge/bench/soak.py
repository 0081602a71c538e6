"""``swarm-bridge bench soak``: the SITL swarm flown for a long time, sampled as it flies.

``swarm-bridge bench soak --n 50 --duration 3600`` flies ``sitl`` (the same run as
``swarm-bridge sitl``: vehicle-sim, the embedded router, the workers' agents; no live
view) and every ``--sample-interval`` s (default 60) records each process's resident
memory and CPU time, the agents' control ticks on time, late and missed, neighbour
states dropped, state samples rejected by the buses, the swarm's members (how many
airborne, how many agents flocking) and the machine's load average (other work may
share the machine: the load says how much).

Outputs in ``--out``: ``samples.csv`` (one row per sample, written as it is taken),
``soak.json`` (the summary and every sample) and ``sitl/`` (the run's own outputs). The
recorder keeps the whole trajectory at ``sim.sample_rate``, which this benchmark sets
to 10 Hz (the lowest the config allows), so the orchestrator's memory grows by the
recording: about 50 vehicles x 7 floats x 10 Hz, 100 MB an hour at N = 50.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
from pathlib import Path
from types import FrameType
from typing import Any

from rich.console import Console
from rich.table import Table

from swarm_bridge.bench.soak_samples import (
    FLOCKING,
    Sample,
    SampleCsv,
    Sampler,
    sample_json,
    summarise,
)
from swarm_bridge.config import load_config
from swarm_bridge.scenario import draw_initial
from swarm_bridge.sitl.processes import ChildFailedError
from swarm_bridge.sitl.run import SitlRun

RECORD_RATE = 10.0
"""Hz of the recorder's trajectory samples during a soak."""
TAKEOFF_TIMEOUT = 300.0
"""s for every vehicle to be airborne (``sitl.takeoff_timeout``): 50 take-offs on a
machine loaded by other work can take longer than the 90 s default."""


def register(kinds: argparse._SubParsersAction) -> None:
    """Add ``soak`` to the ``swarm-bridge bench`` kinds."""
    parser = kinds.add_parser("soak", help="fly the SITL swarm for a long time: memory, CPU, "
                              "ticks on time and drops, sampled", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=Path("configs/aggregation.toml"))
    parser.add_argument("--n", type=int, default=50, help="vehicles")
    parser.add_argument("--duration", type=float, default=3600.0, help="s of flocking")
    parser.add_argument("--sample-interval", type=float, default=60.0,
                        help="s between two samples")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--flavour", choices=("ardupilot", "px4", "mixed"), default="ardupilot")
    parser.add_argument("--workers", type=int, default=0, help="worker processes (0 = cores)")
    parser.add_argument("--rate", type=float, default=None, help="agent control rate, Hz")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-soak"))
    parser.set_defaults(func=run)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"swarm.n": args.n, "swarm.seed": args.seed, "sim.duration": args.duration,
            "sim.sample_rate": RECORD_RATE, "sitl.takeoff_timeout": TAKEOFF_TIMEOUT,
            "sitl.flavour": args.flavour,
            "sitl.workers": args.workers, "agent.rate": args.rate}


def _mb(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def _pct(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{100 * value:.2f} %"


def summary_table(summary: dict[str, Any], title: str) -> Table:
    """Memory and CPU per kind of process (rich)."""
    table = Table(title=title)
    for col in ("process", "count", "RSS start (MB)", "RSS end (MB)", "RSS peak (MB)",
                "RSS growth (MB/h)", "CPU (% of a core)"):
        table.add_column(col, justify="right")
    for row in summary["processes"]:
        cpu = row["cpu_percent_of_core"]
        table.add_row(row["kind"], str(row["processes"]), _mb(row["rss_start_mb"]),
                      _mb(row["rss_end_mb"]), _mb(row["rss_peak_mb"]),
                      _mb(row["rss_growth_mb_per_h"]), "n/a" if cpu is None else f"{cpu:.1f}")
    return table


def swarm_lines(summary: dict[str, Any]) -> list[str]:
    """The swarm's counters over the soak, one line each."""
    return [
        f"control ticks on time: {_pct(summary['on_time_fraction'])} "
        f"({summary['late_ticks']} late, {summary['missed_ticks']} missed, of "
        f"{summary['ticks']}); worst interval {_pct(summary['on_time_worst_interval'])}",
        f"neighbour states dropped: {summary['neighbours_dropped']}; state samples rejected: "
        f"{summary['states_rejected']} of {summary['states_received']}; fewest members seen: "
        f"{summary['members_min']}",
        f"agents flocking: at least {summary['flocking_min']} at every sample; members "
        f"airborne: fewest {summary['airborne_min']}, {summary['airborne_end']} at the end; "
        f"phases at the end: {summary['phases_end']}",
        f"load average (1 min): mean {summary['load1_mean']:.2f}, max "
        f"{summary['load1_max']:.2f} on {summary['cpus']} CPUs",
    ]


def _progress(console: Console, sample: Sample) -> None:
    rss = sum(p.rss_bytes for p in sample.processes) / (1024 * 1024)
    console.print(f"soak t = {sample.t:6.0f} s: {len(sample.processes)} processes, "
                  f"RSS {rss:.0f} MB, ticks {sample.ticks} ({sample.late_ticks} late, "
                  f"{sample.missed_ticks} missed), members {sample.members}, airborne "
                  f"{sample.airborne}, flocking {sample.phases.get(FLOCKING, 0)}, "
                  f"load {sample.load[0]:.2f}")


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    console = Console()
    if not console.is_terminal:  # a log file (nohup): wide enough for the table
        console = Console(width=120)
    overrides = _overrides(args)
    config = load_config(args.config, overrides)
    sysids, initial = draw_initial(config)
    args.out.mkdir(parents=True, exist_ok=True)
    writer = SampleCsv(args.out / "samples.csv")

    def sink(sample: Sample) -> None:
        writer.write(sample)
        _progress(console, sample)

    sampler = Sampler(args.sample_interval, sink)
    result: dict[str, Any] = {
        "command": {"n": args.n, "duration_s": args.duration, "flavour": args.flavour,
                    "sample_interval_s": args.sample_interval, "config": str(args.config),
                    "seed": args.seed, "rate_hz": config.agent.rate},
        "load_before": os.getloadavg()}
    error = None
    sitl = SitlRun(config, args.config, overrides, sysids, initial, args.out / "sitl",
                   seed=args.seed, console=console, live=False, observer=sampler)
    # Explicit, also for SIGINT: a soak started in the background (nohup ... &) inherits
    # SIGINT ignored. Either signal ends the flight; the samples so far are summarised.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)
    try:
        outcome = sitl.run()
        result["sitl_capacity"] = outcome.capacity
        result["metrics"] = outcome.metrics.to_json()
    except (ChildFailedError, TimeoutError, RuntimeError, OSError, KeyboardInterrupt) as exc:
        error = "interrupted" if isinstance(exc, KeyboardInterrupt) else \
            f"{type(exc).__name__}: {exc}"
        console.print(f"swarm-bridge bench soak: the run failed: {error}")
    finally:
        writer.close()
    result["error"] = error
    if sampler.samples:
        result["summary"] = summarise(sampler.samples)
    result["samples"] = [sample_json(s) for s in sampler.samples]
    path = args.out / "soak.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    if "summary" in result:
        summary = result["summary"]
        console.print(summary_table(summary, f"soak: N = {args.n}, {summary['duration_s']:.0f} s "
                                             f"sampled {summary['samples']} times"))
        for line in swarm_lines(summary):
            console.print(line)
    console.print(f"samples in {args.out / 'samples.csv'}, summary in {path}")
    return 0 if error is None else 1
