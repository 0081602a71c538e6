"""Plots of a run: six snapshots like the paper's Figs. 4-5, and the metric time series.

Inputs are in the swarm ENU frame (east x, north y), metres. Drawn with matplotlib's
object-oriented API (a :class:`~matplotlib.figure.Figure` on an Agg canvas): pyplot, its
figure manager and its import are not needed to write a PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from swarm_bridge.flock.geometry import pairwise_distances
from swarm_bridge.metrics import run_series

SNAPSHOTS = 6
SNAPSHOT_MARGINS = {"left": 0.06, "right": 0.99, "bottom": 0.06, "top": 0.93, "wspace": 0.1,
                    "hspace": 0.12}
SERIES_MARGINS = {"left": 0.1, "right": 0.98, "bottom": 0.05, "top": 0.99, "hspace": 0.06}
"""Fixed figure margins (fractions of the figure) where ``tight_layout`` would measure
every tick label once more: a third of a figure's time, for the same layout."""
TITLE_Y = 1.0
"""Axes fraction of the snapshots' titles: where matplotlib puts them when no tick label
is above the axes, given so that it does not measure every axis' labels to find out."""


def _figure(**size: float) -> Figure:
    """A figure on its own Agg canvas (no pyplot: nothing to close afterwards)."""
    figure = Figure(**size)
    FigureCanvasAgg(figure)
    return figure


def plot_snapshots(path: str | Path, times: np.ndarray, states: np.ndarray, *, c: float,
                   destination: np.ndarray | None = None, title: str = "",
                   obstacles: tuple[tuple[float, float, float], ...] = ()) -> None:
    """Six snapshots (agents, neighbour graph edges where distance < c, trails, obstacles
    ``(east, north, radius)`` as grey disks) to a PNG.

    ``states`` (T, N, 2f); only east/north are drawn.
    """
    positions = states[..., :2]
    corners = [positions.reshape(-1, 2)]
    for e, n, r in obstacles:
        corners.append(np.array([[e - r, n - r], [e + r, n + r]]))
    lo = np.concatenate(corners).min(axis=0) - 5.0
    hi = np.concatenate(corners).max(axis=0) + 5.0
    picks = np.linspace(0, len(times) - 1, SNAPSHOTS).round().astype(int)
    fig = _figure(figsize=(13, 8.5))
    axes = fig.subplots(2, 3, sharex=True, sharey=True)
    for ax, k in zip(axes.flat, picks, strict=True):
        # one collection per kind of line: the trails (N) and the graph edges (up to
        # N (N - 1) / 2) drawn as thousands of separate Line2D cost seconds per figure
        ax.add_collection(LineCollection(positions[: k + 1].transpose(1, 0, 2), lw=0.6,
                                         color="0.7", zorder=2))
        for e, n, r in obstacles:
            ax.add_patch(Circle((e, n), r, color="0.45", alpha=0.6, zorder=1))
        now = positions[k]
        dist = pairwise_distances(now)
        ii, jj = np.nonzero(np.triu(dist < c, k=1))
        ax.add_collection(LineCollection(np.stack([now[ii], now[jj]], axis=1), lw=0.7,
                                         color="tab:blue", alpha=0.6, zorder=2))
        ax.scatter(now[:, 0], now[:, 1], s=18, color="tab:red", zorder=3)
        if destination is not None:
            ax.scatter([destination[0]], [destination[1]], marker="x", s=60, color="k", zorder=4)
        ax.set_title(f"t = {times[k]:.1f} s", y=TITLE_Y)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
    for ax in axes[1]:
        ax.set_xlabel("east x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("north y (m)")
    fig.suptitle(title or "flock snapshots (edges: distance < c)")
    fig.subplots_adjust(**SNAPSHOT_MARGINS)
    fig.savefig(path, dpi=110)


def plot_series(path: str | Path, times: np.ndarray, states: np.ndarray, *, dim: int,
                d: float, c: float, safety_distance: float | None = None,
                series: dict[str, np.ndarray] | None = None) -> None:
    """Components, min separation, spacing and velocity mismatch against time, to a PNG.

    ``series``: the run's :func:`~swarm_bridge.metrics.run_series`, if the caller already
    has it (computed from ``states`` otherwise).
    """
    if series is None:
        series = run_series(states, dim, c)
    fig = _figure(figsize=(9, 10))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].step(times, series["components"], where="post")
    axes[0].set_ylabel("components")
    axes[0].set_ylim(bottom=0)
    axes[1].plot(times, series["min_separation"])
    if safety_distance is not None:
        axes[1].axhline(safety_distance, color="tab:red", ls="--", lw=0.8, label="safety")
        axes[1].legend()
    axes[1].set_ylabel("min separation (m)")
    axes[2].plot(times, series["spacing"])
    axes[2].axhline(d, color="k", ls="--", lw=0.8, label=f"d = {d:g} m")
    axes[2].legend()
    axes[2].set_ylabel("mean nearest spacing (m)")
    axes[3].semilogy(times, np.maximum(series["velocity_mismatch"], 1e-6))
    axes[3].axhline(0.1, color="k", ls="--", lw=0.8)
    axes[3].set_ylabel("velocity mismatch (m/s)")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, lw=0.3)
    fig.subplots_adjust(**SERIES_MARGINS)
    fig.savefig(path, dpi=100)
