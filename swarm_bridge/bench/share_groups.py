"""``swarm-bridge bench share --groups G``: state deliveries per worker with and without cells.

A swarm of ``G x group_size`` agents in groups ``group_spacing`` m apart (east of each
other), each group hosted by one worker process on one Zenoh client session of an
embedded router, as ``swarm-bridge sitl`` wires a run. Every agent publishes its state at
``rate`` Hz while its group drifts east at :data:`DRIFT` m/s (so members cross cell
borders) and, at its tick, reads the bus as an agent does (``table()`` and its own
``state()``). Run once with ``share.cells`` off (every worker subscribes to ``state/*``)
and once on (each worker to the cells its agents see). Reported per run:

- deliveries/s per worker: state samples the worker's bus received in the window,
  divided by the window (a count, so the machine's load hardly moves it);
- worker CPU: the worker process's CPU time in the window over the window (a share of one
  core; it depends on the load);
- monitor deliveries/s: what a bus without cells on the router's session received (the
  ``monitor`` view must still see everyone);
- missed neighbours: pairs of agents less than ``flock.b`` apart (at the end) where one
  has no state of the other newer than 0.5 s in its worker's table: 0 means cells lost
  no neighbour.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_bridge.bench.children import kill_left, results_of
from swarm_bridge.flock.params import FlockConfig
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.cells import CellGrid
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.ports import free_tcp_port

SWARM = "bench"
DRIFT = 2.0
"""m/s east: the groups' drift, so that members cross cell borders during a run."""
SPACING = 12.0
"""m between neighbouring members of a group (a square lattice, ``flock.d``)."""
FRESH = 0.5
"""s: a neighbour state older than this at the end counts as missed."""
REACH = FlockConfig().b
HYSTERESIS = 10.0


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def layout(group: int, size: int, spacing: float) -> np.ndarray:
    """(size, 2) ENU m: the members of ``group`` on a square lattice :data:`SPACING` apart,
    the group's lattice starting at x = ``group * spacing``."""
    side = math.ceil(math.sqrt(size))
    k = np.arange(size)
    return np.column_stack([group * spacing + SPACING * (k % side), SPACING * (k // side)])


def compare(groups: int, size: int, spacing: float, rate: float,
            duration: float) -> list[dict[str, Any]]:
    """Both runs (cells off, then on); one result dict each (units in the key names)."""
    return [run_groups(groups, size, spacing, rate, duration, cells) for cells in (False, True)]


def run_groups(groups: int, size: int, spacing: float, rate: float, duration: float,
               cells: bool) -> dict[str, Any]:
    """One run of ``groups`` worker processes of ``size`` agents each."""
    port = free_tcp_port()
    total = groups * size
    zcfg = ZenohConfig(mode="router", listen=(f"tcp/127.0.0.1:{port}",))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    with open_session(zcfg) as session, SwarmBus(session, SWARM) as monitor:
        procs = [subprocess.Popen(
            [sys.executable, "-m", "swarm_bridge.bench.share_groups", str(port), str(g),
             str(size), str(total), str(spacing), str(rate), str(duration), str(int(cells))],
            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for g in range(groups)]
        try:
            for proc in procs:
                assert proc.stdout is not None
                if proc.stdout.readline().strip() != "ready":
                    raise RuntimeError("a bench worker did not start")
            load = os.getloadavg()[0]
            before = monitor.stats.received
            t0 = time.monotonic()
            for proc in procs:
                assert proc.stdin is not None
                proc.stdin.write("go\n")
                proc.stdin.flush()
            while time.monotonic() - t0 < duration:
                time.sleep(0.05)
                monitor.latest()
            monitor_rate = (monitor.stats.received - before) / (time.monotonic() - t0)
            results = results_of(procs)
        finally:
            kill_left(procs)
    deliveries = [r["deliveries_per_s"] for r in results]
    cpu = [r["cpu_fraction_of_core"] for r in results]
    return {
        "cells": cells, "groups": groups, "group_size": size, "group_spacing_m": spacing,
        "rate_hz": rate, "window_s": duration,
        "published_per_s": total * rate,
        "worker_deliveries_per_s_mean": round(float(np.mean(deliveries)), 1),
        "worker_deliveries_per_s_min": round(float(np.min(deliveries)), 1),
        "worker_deliveries_per_s_max": round(float(np.max(deliveries)), 1),
        "worker_cpu_fraction_mean": round(float(np.mean(cpu)), 3),
        "monitor_deliveries_per_s": round(monitor_rate, 1),
        "missed_neighbours": sum(r["missed_neighbours"] for r in results),
        "neighbour_pairs": sum(r["neighbour_pairs"] for r in results),
        "cells_subscribed_max": max(r["cells_subscribed"] for r in results),
        "redeclarations": sum(r["redeclarations"] for r in results),
        "load_average_1min": round(load, 2),
    }


def _worker(port: int, group: int, size: int, total: int, spacing: float, rate: float,
            duration: float, cells: bool) -> None:
    """One group's worker process: ``size`` agents on one client session."""
    grid = CellGrid(side=REACH, reach=REACH, hysteresis=HYSTERESIS) if cells else None
    zcfg = ZenohConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",))
    start = layout(group, size, spacing)
    sysids = range(1 + group * size, 1 + (group + 1) * size)
    with open_session(zcfg) as session, SwarmBus(session, SWARM, cells=grid) as bus:
        hosted = [bus.member(s) for s in sysids]
        deadline = time.monotonic() + 60.0
        while len(bus.members()) < total and time.monotonic() < deadline:
            time.sleep(0.05)
        print("ready", flush=True)
        sys.stdin.readline()
        period = 1.0 / rate
        t0 = time.monotonic()
        received0, cpu0 = bus.stats.received, _cpu()
        tick = 0
        positions = start
        while (target := t0 + tick * period) - t0 < duration:
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            positions = start + np.array([DRIFT * tick * period, 0.0])
            now = time.time()
            for member, (x, y) in zip(hosted, positions, strict=True):
                member.publish(StateRecord(member.sysid, tick, now, (float(x), float(y), 10.0),
                                           (DRIFT, 0.0, 0.0), StatusFlags.FLOCKING,
                                           Flavour.PX4, "OFFBOARD"))
                bus.table()
                bus.state(member.sysid)
            tick += 1
        window = time.monotonic() - t0
        received, cpu = bus.stats.received - received0, _cpu() - cpu0
        table = bus.table()
        missed = pairs = 0
        # every agent of every group: the groups drift alike, so group h is at the
        # lattice of h shifted by the same drift; only this worker's own agents are checked
        for k, s in enumerate(sysids):
            for h in range(total // size):
                others = layout(h, size, spacing) + (positions[0] - start[0])
                near = np.flatnonzero(np.hypot(*(others - positions[k]).T) < REACH)
                for j in near:
                    other = 1 + h * size + int(j)
                    if other == s:
                        continue
                    pairs += 1
                    fresh = table.present[other] and now - table.time[other] < FRESH
                    missed += not fresh
        subscriptions = bus.cell_subscriptions
        cells_held = 0 if subscriptions is None else len(subscriptions.cells)
        redeclared = 0 if subscriptions is None else subscriptions.redeclarations
        print(json.dumps({"deliveries_per_s": received / window,
                          "cpu_fraction_of_core": cpu / window,
                          "missed_neighbours": missed, "neighbour_pairs": pairs,
                          "cells_subscribed": cells_held, "redeclarations": redeclared}),
              flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 9:
        sys.exit("usage: python -m swarm_bridge.bench.share_groups PORT GROUP SIZE TOTAL "
                 "SPACING RATE DURATION CELLS (started by swarm-bridge bench share --groups)")
    _worker(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]),
            float(sys.argv[5]), float(sys.argv[6]), float(sys.argv[7]), sys.argv[8] == "1")
