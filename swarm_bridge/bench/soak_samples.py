"""Samples of a soak run and their summary: each process's memory and CPU, the agents'
control ticks, dropped and rejected states, and the machine's load.

A :class:`Sampler` is the observer of a :class:`~swarm_bridge.sitl.run.SitlRun`: every
``interval`` seconds of flight (and once when the flight ends) it reads, for the run's
own process (recorder and embedded Zenoh router) and each child (``vehicle-sim``, the
workers), the resident set size (``/proc/PID/statm``) and the CPU time used so far
(``/proc/PID/stat``), and the counters the workers publish. :func:`summarise` turns the
samples into start and end memory per kind of process, its growth per hour (least
squares over every sample), CPU in % of one core, and the share of ticks on time.
"""

from __future__ import annotations

import csv
import itertools
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from swarm_bridge.share.codec import StatusFlags
from swarm_bridge.sitl.processes import cpu_seconds
from swarm_bridge.sitl.run import FlightView

FLOCKING = "FLOCKING"
"""The agent phase of a vehicle that flies the flock law."""
ORCHESTRATOR = "orchestrator"
"""Name of the run's own process: the recorder and the embedded Zenoh router."""
MB = 1024 * 1024
"""Bytes in the MiB the summary reports."""


def rss_bytes(pid: int) -> int | None:
    """Resident set size (bytes) of process ``pid`` (Linux /proc), or None if it is gone."""
    try:
        resident = int(Path(f"/proc/{pid}/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return resident * os.sysconf("SC_PAGE_SIZE")


def process_kind(name: str) -> str:
    """The kind of a process by its run name: ``worker 0`` -> ``worker``,
    ``vehicle-sim (px4)`` -> ``vehicle-sim``."""
    return name.split(" ", 1)[0]


@dataclass(frozen=True)
class ProcessSample:
    """One process at one sample: resident memory (bytes), CPU used so far (s)."""

    name: str
    pid: int
    rss_bytes: int
    cpu_s: float


@dataclass(frozen=True)
class Sample:
    """The run at one instant. Counters are cumulative since the agents started."""

    t: float
    """s since t = 0 of the flight."""
    unix_time: float
    load: tuple[float, float, float]
    """The machine's 1, 5 and 15 min load averages."""
    processes: tuple[ProcessSample, ...]
    members: int
    """Swarm members with a live liveliness token, as the recorder sees them."""
    airborne: int
    """Members whose latest state carries the AIRBORNE flag."""
    phases: dict[str, int]
    """How many agents are in each phase (``FLOCKING``, ``PILOT`` ...), as their workers
    last reported."""
    ticks: int
    late_ticks: int
    missed_ticks: int
    neighbours_dropped: int
    """Neighbour states an agent dropped at decision time (non-finite)."""
    states_received: int
    """State samples that reached the workers' and the recorder's buses."""
    states_rejected: int
    """State samples those buses refused (malformed, stale, impostor ...)."""


def probe_processes(processes: Sequence[tuple[str, int]]) -> tuple[ProcessSample, ...]:
    """Memory and CPU of each (name, pid); processes that are gone are left out."""
    out = []
    for name, pid in processes:
        rss, cpu = rss_bytes(pid), cpu_seconds(pid)
        if rss is not None and cpu is not None:
            out.append(ProcessSample(name, pid, rss, cpu))
    return tuple(out)


def take_sample(view: FlightView) -> Sample:
    """Read every process and counter of the run seen in ``view``."""
    processes = [(ORCHESTRATOR, os.getpid())] + [(c.name, c.pid) for c in view.children
                                                 if c.running()]
    workers = view.telemetry.workers()
    agents = [a for w in workers for a in w.get("agents", [])]
    own = view.bus.stats
    phases: dict[str, int] = {}
    for a in agents:
        phases[str(a.get("phase"))] = phases.get(str(a.get("phase")), 0) + 1
    return Sample(
        t=view.elapsed, unix_time=time.time(), load=os.getloadavg(),
        processes=probe_processes(processes), members=len(view.bus.members()),
        airborne=sum(StatusFlags.AIRBORNE in r.record.flags
                     for r in view.bus.latest().values()),
        phases=dict(sorted(phases.items())),
        ticks=sum(int(a.get("ticks", 0)) for a in agents),
        late_ticks=sum(int(a.get("late_ticks", 0)) for a in agents),
        missed_ticks=sum(int(a.get("missed_ticks", 0)) for a in agents),
        neighbours_dropped=sum(int(a.get("neighbours_dropped", 0)) for a in agents),
        states_received=own.received + sum(int(w.get("states_received", 0)) for w in workers),
        states_rejected=sum(own.rejected.values()) + sum(
            sum(int(v) for v in w.get("states_rejected", {}).values()) for w in workers))


class Sampler:
    """Observer of a run: a :class:`Sample` every ``interval`` s of flight, from t = 0, and
    one when the flight ends; each is passed to ``sink`` and kept in :attr:`samples`."""

    def __init__(self, interval: float, sink: Callable[[Sample], None],
                 probe: Callable[[FlightView], Sample] = take_sample) -> None:
        if not interval > 0:
            raise ValueError(f"sample interval must be > 0 s, got {interval}")
        self.interval = interval
        self.sink = sink
        self.probe = probe
        self.samples: list[Sample] = []
        self._due = 0.0

    def __call__(self, view: FlightView) -> None:
        if not view.final and view.elapsed < self._due:
            return
        sample = self.probe(view)
        self.samples.append(sample)
        self.sink(sample)
        while self._due <= view.elapsed:
            self._due += self.interval


# ---------------------------------------------------------------------------- summary
def _slope_per_hour(t: np.ndarray, values: np.ndarray) -> float | None:
    """Least-squares slope of ``values`` against ``t`` (s), per hour; None under 2 times."""
    if t.size < 2 or np.ptp(t) <= 0:
        return None
    return float(np.polyfit(t, values, 1)[0] * 3600.0)


def _kind_rows(samples: Sequence[Sample]) -> list[dict[str, Any]]:
    """Per kind of process: count, RSS at start and end and its growth, mean CPU."""
    first, last = samples[0], samples[-1]
    rows = []
    for kind in dict.fromkeys(process_kind(p.name) for p in first.processes):
        names = [p.name for p in first.processes if process_kind(p.name) == kind]
        series = [(s.t, {p.name: p for p in s.processes}) for s in samples]
        # only the samples where every process of the kind was alive
        kept = [(t, procs) for t, procs in series if all(n in procs for n in names)]
        t = np.array([t for t, _ in kept])
        rss = np.array([sum(procs[n].rss_bytes for n in names) for _, procs in kept]) / MB
        cpu = np.array([sum(procs[n].cpu_s for n in names) for _, procs in kept])
        span = float(t[-1] - t[0]) if t.size else 0.0
        rows.append({
            "kind": kind, "processes": len(names),
            "rss_start_mb": float(rss[0]), "rss_end_mb": float(rss[-1]),
            "rss_peak_mb": float(rss.max()),
            "rss_growth_mb_per_h": _slope_per_hour(t, rss),
            "cpu_percent_of_core": (100.0 * float(cpu[-1] - cpu[0]) / span) if span > 0
            else None,
            "alive_to_end": len(kept) == len(samples) and all(
                n in {p.name for p in last.processes} for n in names),
        })
    return rows


def _on_time(ticks: int, late: int, missed: int) -> float | None:
    """Share of control deadlines met: a skipped deadline counts as a late tick."""
    return None if ticks + missed == 0 else 1.0 - (late + missed) / (ticks + missed)


def summarise(samples: Sequence[Sample]) -> dict[str, Any]:
    """The soak's figures from its samples (at least one), JSON-ready.

    Differences of cumulative counters are taken between the first and last sample, so
    take-off is not counted; ``on_time_worst_interval`` is the lowest share of ticks on
    time between two consecutive samples; ``flocking_min`` the fewest agents flocking at
    any sample after the first.
    """
    if not samples:
        raise ValueError("no samples to summarise")
    first, last = samples[0], samples[-1]
    intervals = [_on_time(b.ticks - a.ticks, b.late_ticks - a.late_ticks,
                          b.missed_ticks - a.missed_ticks)
                 for a, b in itertools.pairwise(samples)]
    known = [x for x in intervals if x is not None]
    load1 = np.array([s.load[0] for s in samples])
    return {
        "samples": len(samples),
        "duration_s": last.t - first.t,
        "processes": _kind_rows(samples),
        "ticks": last.ticks - first.ticks,
        "late_ticks": last.late_ticks - first.late_ticks,
        "missed_ticks": last.missed_ticks - first.missed_ticks,
        "on_time_fraction": _on_time(last.ticks - first.ticks, last.late_ticks - first.late_ticks,
                                     last.missed_ticks - first.missed_ticks),
        "on_time_worst_interval": min(known) if known else None,
        "neighbours_dropped": last.neighbours_dropped - first.neighbours_dropped,
        "states_received": last.states_received - first.states_received,
        "states_rejected": last.states_rejected - first.states_rejected,
        "members_min": min(s.members for s in samples),
        "airborne_min": min(s.airborne for s in samples),
        "airborne_end": last.airborne,
        # the first sample is taken as ``start`` goes out, before any agent reports FLOCKING
        "flocking_min": min(s.phases.get(FLOCKING, 0) for s in samples[1:] or samples),
        "phases_end": last.phases,
        "load1_mean": float(load1.mean()), "load1_max": float(load1.max()),
        "cpus": os.cpu_count(),
    }


# ---------------------------------------------------------------------------- CSV
class SampleCsv:
    """``samples.csv``: one row per sample, written as it is taken (a run cut short keeps
    its rows). Columns: the counters, then ``rss_mb`` and ``cpu_s`` of each process of
    the first sample (empty once a process is gone)."""

    COUNTERS = ("t_s", "unix_time", "load1", "load5", "load15", "members", "airborne",
                "flocking", "ticks", "late_ticks", "missed_ticks", "neighbours_dropped",
                "states_received", "states_rejected")

    def __init__(self, path: Path) -> None:
        self._fh: TextIO = open(path, "w", newline="")  # noqa: SIM115 - closed by close()
        self._writer = csv.writer(self._fh)
        self._names: list[str] | None = None

    def write(self, sample: Sample) -> None:
        if self._names is None:
            self._names = [p.name for p in sample.processes]
            self._writer.writerow([*self.COUNTERS,
                                   *(f"{col}:{n}" for n in self._names
                                     for col in ("rss_mb", "cpu_s"))])
        procs = {p.name: p for p in sample.processes}
        row: list[Any] = [f"{sample.t:.1f}", f"{sample.unix_time:.1f}",
                          *(f"{v:.2f}" for v in sample.load), sample.members,
                          sample.airborne, sample.phases.get(FLOCKING, 0), sample.ticks,
                          sample.late_ticks, sample.missed_ticks, sample.neighbours_dropped,
                          sample.states_received, sample.states_rejected]
        for name in self._names:
            p = procs.get(name)
            row += ["", ""] if p is None else [f"{p.rss_bytes / MB:.2f}", f"{p.cpu_s:.2f}"]
        self._writer.writerow(row)
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def sample_json(sample: Sample) -> dict[str, Any]:
    """A sample as JSON-ready dict."""
    return asdict(sample)
