"""A SITL worker process: hosts several flock agents that share one Zenoh session.

``python -m swarm_bridge.sitl.worker SPEC.json``, where the spec (written by the
orchestrator) names the config file and overrides, the router endpoint, the vehicles
(sysid and pymavlink connection string) and where to write the agents' statistics.
The agents are exactly the standalone agent's class; only the session is shared
(DESIGN section 3), and the flock law: the agents tick in groups of at most
:data:`BATCH`, whose flock commands the host computes in one batched call. SIGTERM or
SIGINT ends the run: the statistics are written, then every agent leaves its vehicle in a
safe mode, all at once, within the :data:`WORKER_GRACE` the orchestrator gives a worker
before SIGKILL.
"""

from __future__ import annotations

import faulthandler
import gc
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import run_agents, shutdown_agents
from swarm_bridge.agent.schedule import group_phase
from swarm_bridge.agent.stats import Samples
from swarm_bridge.config import Config, load_config
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.cells import cell_grid
from swarm_bridge.share.session import open_session

TELEMETRY_PERIOD = 1.0
"""s between two worker-statistics publications for the live view."""
WORKER_GRACE = 15.0
"""s the orchestrator waits after SIGTERM before it SIGKILLs a worker."""
TRACEBACK_SIGNAL = signal.SIGUSR1
"""The signal on which a worker writes every thread's traceback to its log (stdout)."""
CLOSING = 3.0
"""s of the grace period kept for closing the telemetry thread and Zenoh."""
STATS_SAMPLES = 20_000
"""Most lateness and most neighbour-age samples a worker writes in its final statistics.
Each agent keeps the last 200,000 of each; 25 agents' full sets took 13.6 CPU-s to encode
as JSON, longer than :data:`WORKER_GRACE` on a loaded machine, so after an hour the
worker was killed before it left its vehicles safe. 20,000 evenly spaced samples give
the p50 and p99 as well and encode in milliseconds."""
BATCH = 34
"""Most hosted agents whose ticks fall due together (one batched flock command); a
worker's agents are split into groups as even as can be (:func:`group_of`), whose ticks
are spread over the period. 34: ``sitl --config configs/spaced.toml --n 200 --duration
40 --no-live`` (two workers of 100 agents, quiet machine, one or two runs each, in turn)
kept 91.3 / 84.9 % of ticks on time in groups of 16 (neighbour age p99 348 / 606 ms),
95.6 % in 25, 96.6 / 96.3 % in 34 (133 / 246 ms), 95.2 / 93.5 / 96.8 % in 50 and
89.3 % in 100: larger groups share the law's calls and send their state puts in longer
bursts (Zenoh's transmission costs less per put: ``bench share --puts --burst``), until
the last agents of a group step too long after their deadline."""


def freeze_start_up() -> None:
    """Leave the objects made so far (the imported modules, the agents, their links and
    sessions: about 70,000 at N = 200) out of every later garbage collection
    (:func:`gc.freeze`): a worker's full collections traversed them all, one a minute or
    so, each holding the GIL for up to a tenth of a second at N = 200 (a tick group late),
    for garbage that is almost all young."""
    gc.collect()
    gc.freeze()


def group_count(count: int) -> int:
    """The tick groups of a worker of ``count`` agents: ceil(count / BATCH)."""
    return -(-count // BATCH)


def group_of(index: int, count: int) -> int:
    """The tick group of a worker's ``index``-th agent of ``count``: :func:`group_count`
    groups of as even a size as can be (100 agents: 34, 34, 32)."""
    return index // -(-count // group_count(count))


def tick_phase(index: int, count: int, worker: int, workers: int, period: float) -> float:
    """The tick phase (s in the ``period``) of the ``index``-th agent of ``count`` of
    worker ``worker`` of ``workers``: its group's (:func:`group_of`,
    :func:`~swarm_bridge.agent.schedule.group_phase`), on the UNIX clock that every
    worker shares. The groups of one worker were spread by the golden ratio from each
    agent's first step (100 agents: 11.8, 19.1 and 19.1 ms apart), so a group's agents
    fell due as far apart as their first steps were: in ``sitl --n 200`` most batches
    held 10-20 agents, not 34. Now a worker's groups are evenly spaced (16.7 ms), a
    group's agents fall due at the same instant (one batch of 34 or 32), and two
    workers' groups alternate (8.3 ms apart)."""
    return group_phase(group_of(index, count), group_count(count), worker, workers, period)


class StopSignal:
    """The worker's SIGTERM and SIGINT handler: sets ``stop``, and notes when the first
    signal came (:attr:`at`, ``time.monotonic()`` s).

    The event is set from a thread of its own: a handler runs in the main thread between
    two bytecodes, and one that interrupted the main thread's own ``stop.set()`` (a
    second signal, or the first one as the loop ended) waited for the lock that call
    held, for ever: the worker hung until SIGKILL, its statistics unwritten.
    """

    def __init__(self, stop: threading.Event) -> None:
        self.stop = stop
        self.at: float | None = None

    def __call__(self, *_: Any) -> None:
        if self.at is None:
            self.at = time.monotonic()
        threading.Thread(target=self.stop.set, name="stop", daemon=True).start()


def worker_key(prefix: str, swarm: str, index: int) -> str:
    """Zenoh key on which worker ``index`` publishes its statistics (JSON)."""
    return f"{prefix}/{swarm}/sitl/worker/{index}"


def agent_summary(agent: Agent) -> dict[str, Any]:
    """Counters of one agent, JSON-ready."""
    stats = agent.stats
    return {
        "sysid": agent.sysid,
        "phase": agent.phase.name,
        "ticks": stats.ticks,
        "late_ticks": stats.late_ticks,
        "missed_ticks": stats.missed_ticks,
        "neighbours_dropped": stats.neighbours_dropped,
        "setpoints": stats.setpoints_sent,
        "brakes": dict(stats.brake_causes),
        "brake_setpoints": stats.brake_setpoints,
    }


def worker_summary(index: int, agents: list[Agent]) -> dict[str, Any]:
    """Counters of every hosted agent and of the worker's shared bus: state samples
    received and rejected, by reason, and agreed-centroid records accepted and refused
    (for the live view and ``bench soak``)."""
    out: dict[str, Any] = {"worker": index, "agents": [agent_summary(a) for a in agents],
                           "time": time.time()}
    if agents:
        share = agents[0].bus.stats
        out["states_received"] = share.received
        out["states_rejected"] = dict(share.rejected)
        out["centroids_received"] = share.centroids
        out["centroids_rejected"] = dict(share.centroids_rejected)
    return out


def thinned(samples: Sequence[Samples | Sequence[float]], most: int) -> list[float]:
    """At most ``most`` of the samples of all the sequences, evenly spaced (every k-th)."""
    if not samples:
        return []
    data = np.concatenate([s.array() if isinstance(s, Samples) else np.asarray(s, dtype=float)
                           for s in samples])
    return data[::max(1, math.ceil(data.size / most))].tolist()


def final_statistics(index: int, agents: list[Agent]) -> dict[str, Any]:
    """Counters plus lateness and neighbour-age samples (s) for p50/p99, at most
    :data:`STATS_SAMPLES` of each, evenly spaced over the agents' samples."""
    out = worker_summary(index, agents)
    out["lateness"] = thinned([a.stats.lateness for a in agents], STATS_SAMPLES)
    out["neighbour_ages"] = thinned([a.stats.neighbour_ages for a in agents], STATS_SAMPLES)
    return out


def hosted_config(spec: dict[str, Any]) -> Config:
    """The run's config, joined to the orchestrator's router (``spec["router"]``; empty in
    a secure run, whose identity file names it) as a Zenoh client, on the spec's
    ``zenoh_config`` file as base (the worker's mTLS identity in a secure run, the user's
    file in a joined run) or on none (the loopback link to the run's own router)."""
    config = load_config(spec["config"], spec["overrides"])
    router = spec["router"]
    zenoh = msgspec.structs.replace(config.zenoh, mode="client",
                                    config=spec.get("zenoh_config", ""),
                                    connect=(router,) if router else (), listen=(),
                                    multicast_scouting=False)
    return msgspec.structs.replace(config, zenoh=zenoh)


def agent_config(config: Config, spec: dict[str, Any], vehicle: dict[str, Any]) -> Config:
    """``config`` for one vehicle of the spec: its MAVLink signing key (secure runs) and,
    in a 3-D flock, its own take-off altitude (``agent.altitude``, m)."""
    key = spec.get("signing_keys", {}).get(str(vehicle["sysid"]))
    if key is not None:
        mavlink = msgspec.structs.replace(config.mavlink, signing_key=key)
        config = msgspec.structs.replace(config, mavlink=mavlink)
    if vehicle.get("altitude") is not None:
        agent = msgspec.structs.replace(config.agent, altitude=float(vehicle["altitude"]))
        config = msgspec.structs.replace(config, agent=agent)
    return config


def leave_safe(agents: list[Agent], budget: float = WORKER_GRACE - CLOSING) -> None:
    """Leave every hosted vehicle in its exit mode: all exit requests sent at once and their
    acks awaited together, within ``budget`` s (default: the grace period less
    :data:`CLOSING`; the worker passes what is left of it)."""
    needed = max((a.shutdown_timeout for a in agents), default=0.0) + 0.5
    shutdown_agents(agents, timeout=max(min(needed, budget), 0.0))


def write_statistics(path: Path, statistics: dict[str, Any]) -> None:
    """Write the final statistics as JSON at once: to a file beside ``path``, then renamed,
    so that a worker killed while writing leaves no half file to read."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(statistics))
    os.replace(partial, path)


def main(argv: list[str] | None = None) -> int:
    """Run the worker described by the spec file ``argv[0]``."""
    args = sys.argv[1:] if argv is None else argv
    spec = json.loads(Path(args[0]).read_text())
    config = hosted_config(spec)
    logging.basicConfig(level=logging.INFO, stream=sys.stdout,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    stop = threading.Event()
    on_signal = StopSignal(stop)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    # the orchestrator's last word before SIGKILL when the grace period ran out: every
    # thread's traceback into the log, written in C even while the main thread is stuck
    faulthandler.register(TRACEBACK_SIGNAL, file=sys.stdout, all_threads=True)
    index = int(spec["index"])
    session = open_session(config.zenoh)
    bus = SwarmBus(session, config.swarm.id, config.zenoh.prefix,
                   cells=cell_grid(config.share, config.flock.b))
    period = 1.0 / config.agent.rate
    law = Agent.build_law(config)
    count, workers = len(spec["vehicles"]), int(spec["workers"])
    agents = [Agent.connect(agent_config(config, spec, v), v["connection"], bus,
                            sysid=int(v["sysid"]), law=law,
                            tick_phase=tick_phase(k, count, index, workers, period))
              for k, v in enumerate(spec["vehicles"])]
    publisher = session.declare_publisher(worker_key(config.zenoh.prefix, config.swarm.id,
                                                     index))

    def publish_telemetry() -> None:
        while not stop.wait(TELEMETRY_PERIOD):
            publisher.put(json.dumps(worker_summary(index, agents)))

    telemetry = threading.Thread(target=publish_telemetry, name="telemetry", daemon=True)
    telemetry.start()
    print(f"worker {index} hosting sysids {[v['sysid'] for v in spec['vehicles']]}", flush=True)
    freeze_start_up()
    try:
        run_agents(agents, stop)
    finally:
        stop.set()
        # the flight's statistics first, then the vehicles, all within the grace period
        # that the orchestrator counts from its SIGTERM
        begun = time.monotonic() if on_signal.at is None else on_signal.at
        write_statistics(Path(spec["stats"]), final_statistics(index, agents))
        print(f"worker {index}: statistics of {len(agents)} agents written "
              f"{time.monotonic() - begun:.1f} s after the stop", flush=True)
        leave_safe(agents, WORKER_GRACE - CLOSING - (time.monotonic() - begun))
        telemetry.join(timeout=2.0)
        publisher.undeclare()
        bus.close()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
