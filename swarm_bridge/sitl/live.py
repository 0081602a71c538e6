"""The live views of a SITL run: the terminal (rich: elapsed time, members and flock
metrics) and the Rerun feed (:class:`RerunFeed`, the recorder's samples as they come)."""

from __future__ import annotations

import json
import threading
from typing import Any

import numpy as np
import zenoh
from rich.table import Table

from swarm_bridge.metrics import component_count, min_separation, spacing_mean
from swarm_bridge.rerun_log import FlockLog
from swarm_bridge.sitl.recorder import Recorder

FEED_PERIOD = 0.1
"""s between two forwards of new samples to Rerun."""


class RerunFeed:
    """Forwards every complete sample of ``recorder`` to ``log`` in a thread, every
    :data:`FEED_PERIOD`, from :meth:`start` to :meth:`finish`: the Rerun stream holds
    exactly the samples of ``trajectory.csv`` (a sample before every vehicle was seen
    once is skipped, as the recording drops it)."""

    def __init__(self, recorder: Recorder, log: FlockLog) -> None:
        self.recorder = recorder
        self.log = log
        self._next = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rerun-feed", daemon=True)
        self._lock = threading.Lock()

    def start(self) -> None:
        """Begin forwarding."""
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(FEED_PERIOD):
            self._forward()

    def _forward(self) -> None:
        with self._lock:
            samples = self.recorder.samples_since(self._next)
            self._next += len(samples)
            sysids = np.asarray(self.recorder.sysids)
            for t, states in samples:
                if not np.isnan(states).any():
                    self.log.log(t, sysids, states[:, :3], states[:, 3:])

    def finish(self) -> None:
        """Stop the thread and forward what is left (call after the recorder stopped)."""
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(timeout=5.0)
        self._forward()


class WorkerTelemetry:
    """The latest statistics each worker published (JSON on ``.../sitl/worker/<k>``).

    Kept per worker and the sysids it hosts: the parts of a swarm joined from several
    machines each have a worker 0, publishing on the same key.
    """

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._lock = threading.Lock()
        self._latest: dict[tuple[int, tuple[int, ...]], dict[str, Any]] = {}
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            data = json.loads(sample.payload.to_bytes())
            worker = (int(data["worker"]), tuple(int(a["sysid"]) for a in data["agents"]))
        except (ValueError, KeyError, TypeError):
            return
        with self._lock:
            self._latest[worker] = data

    def workers(self) -> list[dict[str, Any]]:
        """Every worker's latest statistics (its agents and its bus counters)."""
        with self._lock:
            return list(self._latest.values())

    def agents(self) -> list[dict[str, Any]]:
        """Every agent's latest counters, over all workers."""
        with self._lock:
            return [a for w in self._latest.values() for a in w.get("agents", [])]

    def agent_phases(self) -> dict[int, str]:
        """The latest reported phase of each agent, by sysid."""
        return {int(a["sysid"]): str(a.get("phase")) for a in self.agents()
                if a.get("sysid") is not None}

    def phases(self, sysids: list[int]) -> set[str]:
        """The set of phases the given agents are in (``"unreported"`` for silent ones)."""
        reported = self.agent_phases()
        return {reported.get(s, "unreported") for s in sysids}

    def close(self) -> None:
        self._subscriber.undeclare()


def status_table(*, phase: str, elapsed: float, duration: float, expected: int, members: int,
                 sample: np.ndarray | None, dim: int, d: float, c: float,
                 agents: list[dict[str, Any]], rejected: int) -> Table:
    """One screen of run status; ``sample`` is (N, 6) ENU or None before the first sample."""
    table = Table(title=f"swarm-bridge sitl: {phase}", show_header=False, min_width=48)
    table.add_column("what", style="bold")
    table.add_column("value", justify="right")
    table.add_row("elapsed", f"{elapsed:5.1f} / {duration:.0f} s")
    table.add_row("members alive", f"{members} / {expected}")
    if sample is not None and not np.isnan(sample).any():
        positions = sample[:, :dim]
        table.add_row(f"components (c = {c:g} m)", str(component_count(positions, c)))
        sep = min_separation(positions)
        table.add_row("min separation", "n/a" if not np.isfinite(sep) else f"{sep:.2f} m")
        spacing = spacing_mean(positions)
        table.add_row(f"spacing / d (d = {d:g} m)",
                      "n/a" if not np.isfinite(spacing) else f"{spacing / d:.3f}")
    ticks = sum(a.get("ticks", 0) for a in agents)
    late = sum(a.get("late_ticks", 0) for a in agents)
    table.add_row("late ticks", f"{late} / {ticks}")
    phases: dict[str, int] = {}
    for a in agents:
        phases[a.get("phase", "?")] = phases.get(a.get("phase", "?"), 0) + 1
    table.add_row("agent phases", ", ".join(f"{k} {v}" for k, v in sorted(phases.items())) or "-")
    table.add_row("rejected samples", str(rejected))
    return table
