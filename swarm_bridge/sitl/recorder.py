"""The recorder: samples the swarm's shared states at a fixed rate, as the swarm sees itself.

It reads what the agents publish on Zenoh (their own ENU estimate from
GLOBAL_POSITION_INT), advances each state to the sample time by its velocity (bounded, as
the agents' neighbour tables do) and keeps (T, N, 6) ENU samples for the run outputs.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_bridge.share.bus import Received, SwarmBus
from swarm_bridge.share.codec import StatusFlags
from swarm_bridge.share.neighbours import StateTable

MAX_EXTRAPOLATION = 0.5
"""s: a state is advanced by its velocity for at most this long."""
_POSITION = np.array([0, 1, 4])
_VELOCITY = np.array([2, 3, 5])
"""The rows of :attr:`StateTable.state` that hold ENU x, y, z and vx, vy, vz."""


@dataclass
class Recording:
    """Samples of a run: ``times`` (T,) s from the start, ``states`` (T, N, 6) ENU m, m/s."""

    times: np.ndarray
    states: np.ndarray
    sysids: np.ndarray
    missing: int
    """Vehicle-samples for which no live state existed (the last known one was repeated)."""
    ages: np.ndarray
    """(T, N) age in s of the state each sample was built from."""
    start: float
    """UNIX time (s) of t = 0."""


def snapshot_states(latest: dict[int, Received], sysids: Sequence[int],
                    now: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) ENU states advanced to ``now`` (UNIX s) and a (N,) mask of who was present."""
    out = np.full((len(sysids), 6), np.nan)
    present = np.zeros(len(sysids), dtype=bool)
    for k, sysid in enumerate(sysids):
        got = latest.get(int(sysid))
        if got is None:
            continue
        rec = got.record
        age = min(max(now - rec.time, 0.0), MAX_EXTRAPOLATION)
        out[k, :3] = np.asarray(rec.position) + age * np.asarray(rec.velocity)
        out[k, 3:] = rec.velocity
        present[k] = True
    return out, present


def snapshot_table(table: StateTable, sysids: np.ndarray,
                   now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`snapshot_states` from the bus's :class:`StateTable` in a few array operations,
    with the (N,) ages (s, NaN where absent) of the states the samples were built from."""
    present = table.present[sysids]
    raw_ages = now - table.time[sysids]
    ages = np.where(present, raw_ages, np.nan)
    dt = np.minimum(np.maximum(raw_ages, 0.0), MAX_EXTRAPOLATION)
    block = table.state[:, sysids]  # rows x, y, vx, vy, z, vz
    velocity = block[_VELOCITY].T
    out = np.concatenate((block[_POSITION].T + dt[:, None] * velocity, velocity), axis=1)
    out[~present] = np.nan
    return out, present, ages


def all_flagged(bus: SwarmBus, sysids: Sequence[int], flag: StatusFlags) -> bool:
    """Whether every sysid has a live state carrying ``flag``."""
    latest = bus.latest()
    return all(s in latest and flag in latest[s].record.flags for s in sysids)


class Recorder:
    """Samples ``bus`` at ``rate`` Hz in a thread between :meth:`start` and :meth:`stop`."""

    def __init__(self, bus: SwarmBus, sysids: Sequence[int], rate: float) -> None:
        self.bus = bus
        self.sysids = [int(s) for s in sysids]
        self.period = 1.0 / rate
        self._times: list[float] = []
        self._states: list[np.ndarray] = []
        self._ages: list[np.ndarray] = []
        self._missing = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._start_wall = 0.0
        self._lock = threading.Lock()

    @property
    def started(self) -> bool:
        """Whether :meth:`start` was called."""
        return self._thread.ident is not None

    @property
    def start_time(self) -> float:
        """UNIX time (s) of t = 0 (after :meth:`start`)."""
        return self._start_wall

    def start(self, at: float | None = None) -> None:
        """Start sampling; t = 0 is ``at`` (UNIX s, not later than now), default now."""
        now = time.time()
        self._start_wall = now if at is None else min(at, now)
        self._thread.start()

    def _run(self) -> None:
        last = np.full((len(self.sysids), 6), np.nan)
        sysids = np.array(self.sysids, dtype=np.intp)
        next_at = time.monotonic()
        while not self._stop.is_set():
            now = time.time()
            states, present, ages = snapshot_table(self.bus.table(), sysids, now)
            states[~present] = last[~present]
            last = states
            with self._lock:
                self._missing += int((~present).sum())
                self._times.append(now - self._start_wall)
                self._states.append(states)
                self._ages.append(ages)
            # on schedule, the next deadline; late (a stalled thread), half a period from
            # now: never a burst, never two samples in one millisecond of trajectory.csv
            next_at = max(next_at + self.period, time.monotonic() + self.period / 2)
            self._stop.wait(max(next_at - time.monotonic(), 0.0))

    def samples_since(self, index: int) -> list[tuple[float, np.ndarray]]:
        """The samples from number ``index`` on: (t s, (N, 6) ENU states), in order."""
        with self._lock:
            return list(zip(self._times[index:], self._states[index:], strict=True))

    def latest_sample(self) -> np.ndarray | None:
        """The newest (N, 6) sample, for the live view."""
        with self._lock:
            return self._states[-1] if self._states else None

    def stop(self) -> Recording:
        """Stop sampling and return what was recorded (samples before every vehicle was
        seen once are dropped, so every row is a real state)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        with self._lock:
            times = np.array(self._times)
            states = np.stack(self._states) if self._states else np.empty((0, len(self.sysids), 6))
            ages = np.stack(self._ages) if self._ages else np.empty((0, len(self.sysids)))
        complete = ~np.isnan(states).any(axis=(1, 2))
        return Recording(times[complete], states[complete], np.array(self.sysids),
                         self._missing, ages[complete], self._start_wall)
