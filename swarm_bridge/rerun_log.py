"""The flock on a Rerun timeline: a recording file (``.rrd``) or a live viewer.

Entities (swarm ENU frame, metres; timeline ``time``, seconds from the start of the run):

- ``swarm/agents``: one point per agent, labelled with its sysid (``Points3D``);
- ``swarm/velocity``: one arrow per agent, its velocity in m/s drawn as metres
  (``Arrows3D``);
- ``swarm/links``: one segment per pair closer than c, who sees whom in the
  neighbourhood graph (``LineStrips3D``);
- ``swarm/agreed_centroid``: the live agents' agreed flock-centroid estimates, one point
  per agent that sent one, labelled with its sysid (``Points3D``; only ``monitor`` has
  them, and only while the flock navigates);
- ``world/obstacles``: the vertical cylinders, static (``Cylinders3D``), and
  ``world/destination`` the navigation destination, static (``Points3D``);
- ``metrics/<name>``: components, min separation (m), spacing (m) and velocity
  mismatch (m/s) per sample (``Scalars``).

:class:`FlockLog` logs these to any Rerun recording stream, sample by sample, so that
``sim --rerun FILE.rrd`` (:func:`write_recording`, after the run) and the live views of
``sitl`` and ``monitor`` (:mod:`swarm_bridge.rerun_live`, while flying) write the same
entities. Writing a file needs no viewer and no network: the stream is saved straight to
disk (``RecordingStream.save``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarm_bridge.flock.geometry import pairwise_distances
from swarm_bridge.metrics import run_series

if TYPE_CHECKING:
    import rerun as rr

APPLICATION_ID = "swarm_bridge"
OBSTACLE_HEIGHT = 40.0
"""m: drawn height of an obstacle cylinder (obstacles are infinitely tall to the flock)."""


class FlockLog:
    """Logs a flock's samples to the Rerun recording stream ``rec``.

    ``c`` is the neighbourhood range (m, the links drawn); the obstacles ``(east, north,
    radius)`` (m) and the destination ((2,) or (3,) ENU m, or None) are logged once, as
    static entities.
    """

    def __init__(self, rec: rr.RecordingStream, *, c: float,
                 obstacles: tuple[tuple[float, float, float], ...] = (),
                 destination: np.ndarray | None = None) -> None:
        import rerun as rr

        self.rec = rec
        self.c = c
        self.samples = 0
        """How many samples were logged."""
        if obstacles:
            table = np.asarray(obstacles, dtype=float)
            centers = np.column_stack([table[:, :2], np.full(len(table), OBSTACLE_HEIGHT / 2)])
            rec.log("world/obstacles", rr.Cylinders3D(
                lengths=np.full(len(table), OBSTACLE_HEIGHT), radii=table[:, 2],
                centers=centers, colors=[120, 120, 120, 160]), static=True)
        if destination is not None:
            goal = np.zeros(3)
            goal[:len(destination[:3])] = destination[:3]
            rec.log("world/destination", rr.Points3D([goal], radii=1.0, colors=[0, 0, 0]),
                    static=True)

    def log(self, t: float, sysids: np.ndarray, positions: np.ndarray,
            velocities: np.ndarray,
            agreed: dict[int, tuple[float, float, float]] | None = None) -> None:
        """One sample at ``t`` (s on the timeline): positions and velocities (N, 3), ENU m
        and m/s, of the agents ``sysids`` (N,), their links and the flock metrics, and the
        agreed centroid estimates (ENU m) by sysid, if any."""
        import rerun as rr

        rec = self.rec
        p, v = np.asarray(positions, dtype=float), np.asarray(velocities, dtype=float)
        rec.set_time("time", duration=float(t))
        rec.log("swarm/agents", rr.Points3D(p, labels=[str(int(s)) for s in sysids], radii=0.8))
        rec.log("swarm/velocity", rr.Arrows3D(origins=p, vectors=v))
        ii, jj = np.nonzero(np.triu(pairwise_distances(p) < self.c, k=1))
        rec.log("swarm/links", rr.LineStrips3D(np.stack([p[ii], p[jj]], axis=1)))
        if agreed:
            rec.log("swarm/agreed_centroid", rr.Points3D(
                list(agreed.values()), labels=[str(s) for s in agreed], radii=0.5,
                colors=[200, 60, 60]))
        series = run_series(np.concatenate([p, v], axis=-1)[None], 3, self.c)
        for name, values in series.items():
            value = float(values[0])
            if np.isfinite(value):
                rec.log(f"metrics/{name}", rr.Scalars(value))
        self.samples += 1

    def close(self) -> None:
        """Flush what was logged and close the stream's sinks (file, viewer connection)."""
        self.rec.flush()
        self.rec.disconnect()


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
    log = FlockLog(rec, c=c, obstacles=obstacles, destination=destination)
    for index in range(0, len(times), every):
        log.log(times[index], sysids, positions[index], velocities[index])
    log.close()
