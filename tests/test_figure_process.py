"""swarm_bridge.figure_process: figures drawn in a child, the same files, failures raised."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import numpy as np
import pytest

from swarm_bridge.figure_process import FigureError, FigureProcess
from swarm_bridge.plots import plot_series, plot_snapshots


def _run(n: int = 5, samples: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """A small made-up trajectory: times (T,), states (T, N, 4) drifting apart."""
    rng = np.random.default_rng(3)
    times = np.linspace(0.0, 3.0, samples)
    start = rng.uniform(-20.0, 20.0, (n, 2))
    velocity = rng.uniform(-1.0, 1.0, (n, 2))
    positions = start[None] + times[:, None, None] * velocity[None]
    states = np.concatenate([positions, np.broadcast_to(velocity, positions.shape)], axis=2)
    return times, states


def test_the_child_writes_the_same_files_as_drawing_here(tmp_path: Path) -> None:
    times, states = _run()
    with FigureProcess() as figures:
        figures.draw("plot_snapshots", tmp_path / "child_snap.png", times, states, c=30.0,
                     title="t")
        figures.draw("plot_series", tmp_path / "child_series.png", times, states, dim=2,
                     d=12.0, c=30.0)
        figures.wait()
    plot_snapshots(tmp_path / "here_snap.png", times, states, c=30.0, title="t")
    plot_series(tmp_path / "here_series.png", times, states, dim=2, d=12.0, c=30.0)
    for kind in ("snap", "series"):
        child = (tmp_path / f"child_{kind}.png").read_bytes()
        assert child == (tmp_path / f"here_{kind}.png").read_bytes(), kind
        assert child.startswith(b"\x89PNG")


def test_a_failing_figure_raises_with_the_childs_traceback(tmp_path: Path) -> None:
    times, states = _run()
    with FigureProcess() as figures:
        figures.draw("plot_series", tmp_path / "ok.png", times, states, dim=2, d=12.0, c=30.0)
        figures.draw("plot_snapshots", tmp_path / "missing" / "bad.png", times, states,
                     c=30.0)
        with pytest.raises(FigureError, match="plot_snapshots") as failure:
            figures.wait()
    assert "FileNotFoundError" in str(failure.value)
    assert (tmp_path / "ok.png").stat().st_size > 0  # the other figure is still written


def test_bad_arguments_fail_in_the_child_not_silently(tmp_path: Path) -> None:
    with FigureProcess() as figures:
        figures.draw("plot_series", tmp_path / "x.png", np.zeros(3), np.zeros((2, 2, 4)),
                     dim=2, d=12.0, c=30.0)
        with pytest.raises(FigureError, match="plot_series"):
            figures.wait()


def test_an_unknown_figure_is_refused_here() -> None:
    with FigureProcess() as figures, pytest.raises(ValueError, match="unknown figure"):
        figures.draw("savefig", "x.png")


def test_leaving_without_waiting_ends_every_child(tmp_path: Path) -> None:
    times, states = _run()
    with pytest.raises(KeyError), FigureProcess() as figures:
        figures.draw("plot_series", tmp_path / "s.png", times, states, dim=2, d=12.0, c=30.0)
        raise KeyError("the caller failed")
    assert multiprocessing.active_children() == []


def test_no_figures_is_a_quick_clean_wait() -> None:
    figures = FigureProcess()
    figures.wait()
    figures.close()
    assert multiprocessing.active_children() == []
