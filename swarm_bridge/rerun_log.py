"""A Rerun recording (``.rrd``) of a run: the flock in 3-D on a timeline.

Entities (swarm ENU frame, metres; timeline ``time``, seconds from the start of the run):

- ``swarm/agents``: one point per agent, labelled with its sysid (``Points3D``);
- ``swarm/velocity``: one arrow per agent, its velocity in m/s drawn as metres
  (``Arrows3D``);
- ``swarm/links``: one segment per pair closer than c, who sees whom in the
  neighbourhood graph (``LineStrips3D``);
- ``world/obstacles``: the vertical cylinders, static (``Cylinders3D``), and
  ``world/destination`` the navigation destination, static (``Points3D``);
- ``metrics/<name>``: components, min separation (m), spacing (m) and velocity
  mismatch (m/s) per sample (``Scalars``).

Writing a file needs no viewer and no network: the recording stream is saved straight
to disk (``RecordingStream.save``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_bridge.flock.geometry import pairwise_distances
from swarm_bridge.metrics import run_series

APPLICATION_ID = "swarm_bridge"
OBSTACLE_HEIGHT = 40.0
"""m: drawn height of an obstacle cylinder (obstacles are infinitely tall to the flock)."""


def write_recording(path: str | Path, times: np.ndarray, sysids: np.ndarray,
                    positions: np.ndarray, velocities: np.ndarray, *, c: float,
                    obstacles: tuple[tuple[float, float, float], ...] = (),
                    destination: np.ndarray | None = None, every: int = 1) -> None:
    """Write a run to the Rerun file ``path``.

    Parameters
    ----------
    times : (T,) s; ``sysids`` (N,).
    positions, velocities : (T, N, 3) ENU m and m/s (a planar flock at its altitude).
    c : neighbourhood range, m (the links drawn).
    obstacles : vertical cylinders ``(east, north, radius)``, m.
    destination : (2,) or (3,) ENU m, or None.
    every : log one sample in this many (the metrics too).
    """
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID)
    rec.save(str(path))
    labels = [str(int(s)) for s in sysids]
    if obstacles:
        table = np.asarray(obstacles, dtype=float)
        centers = np.column_stack([table[:, :2], np.full(len(table), OBSTACLE_HEIGHT / 2)])
        rec.log("world/obstacles", rr.Cylinders3D(
            lengths=np.full(len(table), OBSTACLE_HEIGHT), radii=table[:, 2], centers=centers,
            colors=[120, 120, 120, 160]), static=True)
    if destination is not None:
        goal = np.zeros(3)
        goal[:len(destination[:3])] = destination[:3]
        rec.log("world/destination", rr.Points3D([goal], radii=1.0, colors=[0, 0, 0]),
                static=True)
    series = run_series(np.concatenate([positions, velocities], axis=-1)[::every], 3, c)
    for k, index in enumerate(range(0, len(times), every)):
        rec.set_time("time", duration=float(times[index]))
        p, v = positions[index], velocities[index]
        rec.log("swarm/agents", rr.Points3D(p, labels=labels, radii=0.8))
        rec.log("swarm/velocity", rr.Arrows3D(origins=p, vectors=v))
        ii, jj = np.nonzero(np.triu(pairwise_distances(p) < c, k=1))
        rec.log("swarm/links", rr.LineStrips3D(np.stack([p[ii], p[jj]], axis=1)))
        for name, values in series.items():
            value = float(values[k])
            if np.isfinite(value):
                rec.log(f"metrics/{name}", rr.Scalars(value))
    rec.flush()
    rec.disconnect()
