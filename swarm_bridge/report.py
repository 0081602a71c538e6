"""Run outputs shared by ``sim`` and ``sitl`` (DESIGN section 6).

``trajectory.csv`` (``t,sysid,x,y,z,vx,vy,vz``, ENU), ``metrics.json``, a one-screen
metrics summary, and the plots (see :mod:`swarm_bridge.plots`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from swarm_bridge.fixed_text import format_rows
from swarm_bridge.metrics import Metrics

TRAJECTORY_HEADER = "t,sysid,x,y,z,vx,vy,vz"


def spatial_states(states: np.ndarray, dim: int, altitude: float) -> np.ndarray:
    """(T, N, 6) ENU states; a planar flock (dim 2) flies at ``altitude`` m with vz = 0."""
    if dim == 3:
        return states
    t, n, _ = states.shape
    out = np.zeros((t, n, 6))
    out[..., 0:2] = states[..., 0:2]
    out[..., 2] = altitude
    out[..., 3:5] = states[..., 2:4]
    return out


TRAJECTORY_DECIMALS: list[int | None] = [3, None, 4, 4, 4, 4, 4, 4]
"""The printf format of a ``trajectory.csv`` row, ``%.3f,%d,%.4f,...``: t (s), sysid, ENU
x y z (m), vx vy vz (m/s) (:func:`swarm_bridge.fixed_text.printf_format`)."""
ROWS_PER_WRITE = 1 << 15
"""Rows formatted at once (a few MB of layout, :func:`swarm_bridge.fixed_text.format_rows`)."""


def write_trajectory_csv(path: str | Path, times: np.ndarray, sysids: np.ndarray,
                         states6: np.ndarray) -> None:
    """One row per vehicle per sample; ``states6`` (T, N, 6) ENU m and m/s.

    The bytes of ``numpy.savetxt`` with the row format of :data:`TRAJECTORY_DECIMALS`,
    formatted a block of rows at a time on whole columns (:mod:`swarm_bridge.fixed_text`).
    """
    t, n, _ = states6.shape
    table = np.empty((t * n, 8))
    table[:, 0] = np.repeat(times, n)
    table[:, 1] = np.tile(sysids, t)
    table[:, 2:] = states6.reshape(t * n, 6)
    with open(path, "wb") as out:
        out.write(TRAJECTORY_HEADER.encode("ascii") + b"\n")
        for start in range(0, t * n, ROWS_PER_WRITE):
            out.write(format_rows(table[start:start + ROWS_PER_WRITE], TRAJECTORY_DECIMALS))


def read_trajectory_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`write_trajectory_csv`: ``times`` (T,), ``sysids`` (N,), (T, N, 6).

    Every sample must hold every vehicle (as the writers guarantee).
    """
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    times = np.unique(table[:, 0])
    sysids = np.unique(table[:, 1]).astype(int)
    if table.shape[0] != times.size * sysids.size:
        raise ValueError(f"{path}: not every sample holds every vehicle")
    order = np.lexsort((table[:, 1], table[:, 0]))
    states = table[order, 2:].reshape(times.size, sysids.size, 6)
    return times, sysids, states


def write_metrics_json(path: str | Path, metrics: Metrics) -> None:
    """``metrics.json`` with the keys of DESIGN section 6 (null where not defined)."""
    Path(path).write_text(json.dumps(metrics.to_json(), indent=2) + "\n")


def metrics_table(metrics: Metrics, d: float, title: str) -> Table:
    """A rich table of one run's metrics, units in the labels."""

    def fmt(value: float | None, unit: str = "", digits: int = 2) -> str:
        return "n/a" if value is None else f"{value:.{digits}f}{unit}"

    table = Table(title=title, show_header=False)
    table.add_column("metric", style="bold")
    table.add_column("value", justify="right")
    table.add_row("agents", str(metrics.n))
    table.add_row("strategy", metrics.strategy)
    table.add_row("duration", fmt(metrics.duration, " s", 1))
    table.add_row("components (1 = one flock)", str(metrics.components))
    table.add_row("min separation", fmt(metrics.min_separation, " m"))
    table.add_row("spacing mean", fmt(metrics.spacing_mean, " m"))
    table.add_row(f"spacing / d (d = {d:g} m)", fmt(metrics.spacing_ratio, "", 3))
    table.add_row("velocity mismatch", fmt(metrics.velocity_mismatch, " m/s", 3))
    table.add_row("convergence time", fmt(metrics.convergence_time, " s", 1))
    table.add_row("navigation error", fmt(metrics.navigation_error, " m"))
    if metrics.altitude_min is not None and metrics.altitude_max is not None:
        table.add_row("altitudes (3-D)",
                      f"{metrics.altitude_min:.1f} to {metrics.altitude_max:.1f} m")
    return table


def print_summary(metrics: Metrics, d: float, title: str, out_dir: Path,
                  console: Console | None = None) -> None:
    """Print the metrics table and where the files are."""
    console = console or Console()
    console.print(metrics_table(metrics, d, title))
    console.print(f"outputs in [bold]{out_dir}[/bold]")
