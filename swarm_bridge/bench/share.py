"""``swarm-bridge bench share``: the cost and latency of the state path over Zenoh.

With ``--puts``, the CPU of a SITL worker's puts and receptions instead
(:mod:`.share_puts`): ``--workers`` processes of ``--members`` agents on the sitl's
loopback wiring, bursts of ``--burst`` puts.

With ``--groups G``, the comparison of spatial cell keys instead
(:mod:`.share_groups`): G worker processes of ``--group-size`` agents, groups
``--group-spacing`` m apart, deliveries per second per worker with ``share.cells`` off
and on.

Otherwise a publisher subprocess hosts ``--members`` agents on one Zenoh session (as a SITL worker
does) and publishes each one's state at ``--rate`` Hz over loopback TCP to this process,
whose :class:`~swarm_bridge.share.bus.SwarmBus` receives them. Reported:

- callback: wall time of the bus's per-sample work (key lookup, decode, checks, locked
  store), done when a read of the bus drains Zenoh's queue: each read's time over the
  samples it drained, p50/p99 in microseconds;
- cpu per sample: this process's CPU time (all threads, Zenoh's included) during the
  run, less the idle rate measured before it, divided by the samples received;
- latency: the time a read took a member's newest sample from the queue minus its
  record's time, stamped just before ``put`` in the publisher, p50/p99/max in
  milliseconds (same host clock);
  this process reads the bus every :data:`READ_PERIOD` s, as a busy control loop would.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from swarm_bridge.bench.share_groups import compare
from swarm_bridge.bench.share_puts import run_puts
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.ports import free_tcp_port

SWARM = "bench"
READ_PERIOD = 0.001
"""s between two reads of the bus while the publisher runs."""


class _TimedBus(SwarmBus):
    """A SwarmBus whose reads record their cost per sample and each new state's latency."""

    def __init__(self, session: zenoh.Session) -> None:
        self.costs_ns: list[float] = []
        self.latencies: list[float] = []
        self.drained = 0
        super().__init__(session, SWARM)

    def _drain(self) -> None:
        before = self._counters.received
        held = self._table.time.copy()
        t0 = time.perf_counter_ns()
        super()._drain()
        t1 = time.perf_counter_ns()
        arrived = time.time()  # within a few microseconds of the bus's own stamp
        count = self._counters.received - before
        if count:
            self.drained += count
            self.costs_ns.extend([(t1 - t0) / count] * count)
            changed = self._table.time != held
            self.latencies.extend((arrived - self._table.time[changed]).tolist())


def register(kinds: argparse._SubParsersAction) -> None:
    parser = kinds.add_parser("share", help="SwarmBus callback cost and loopback latency",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=int, nargs="+", default=[10, 50],
                        help="publishing agents in the publisher process (one run each)")
    parser.add_argument("--rate", type=float, default=20.0, help="Hz per agent")
    parser.add_argument("--duration", type=float, default=10.0, help="s per run")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    parser.add_argument("--groups", type=int, default=0,
                        help="instead: this many groups of --group-size agents, one worker "
                             "process each, deliveries per worker with and without share.cells")
    parser.add_argument("--group-size", type=int, default=50, help="agents per group")
    parser.add_argument("--group-spacing", type=float, default=1000.0,
                        help="m between the groups (east)")
    parser.add_argument("--puts", action="store_true",
                        help="instead: the CPU of a SITL worker's puts and receptions")
    parser.add_argument("--workers", type=int, default=2, help="--puts: worker processes")
    parser.add_argument("--burst", type=int, default=16,
                        help="--puts: puts a worker makes back to back")
    parser.set_defaults(func=run)


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def bench_once(members: int, rate: float, duration: float) -> dict[str, float]:
    """One run; returns the measured numbers (units in the key names)."""
    port = free_tcp_port()
    zcfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",))
    with open_session(zcfg) as session, _TimedBus(session) as bus:
        idle_window = 2.0
        c0, t0 = _cpu(), time.monotonic()
        time.sleep(idle_window)
        idle_rate = (_cpu() - c0) / (time.monotonic() - t0)
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
        proc = subprocess.Popen(
            [sys.executable, "-m", "swarm_bridge.bench.share", "--publisher", str(port),
             str(members), str(rate), str(duration)], env=env, stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None
            proc.stdout.readline()                       # "ready": session open, members declared
            deadline = time.monotonic() + 30.0
            while len(bus.members()) < members and time.monotonic() < deadline:
                time.sleep(0.01)
            bus.costs_ns.clear()
            bus.latencies.clear()
            c1, t1 = _cpu(), time.monotonic()
            done = threading.Event()
            reader = threading.Thread(target=lambda: (proc.stdout.readline(), done.set()),
                                      daemon=True)  # "done"
            reader.start()
            while not done.wait(READ_PERIOD):
                bus.latest()
            bus.latest()
            c2, t2 = _cpu(), time.monotonic()
            samples = bus.drained
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
    costs = np.array(bus.costs_ns, dtype=float) / 1000.0
    lat = np.array(bus.latencies) * 1000.0
    window = t2 - t1
    busy = (c2 - c1) - idle_rate * window
    return {
        "members": members, "rate_hz": rate, "window_s": round(window, 3), "samples": samples,
        "samples_per_s": round(samples / duration, 1),
        "expected_per_s": members * rate,
        "callback_us_p50": round(float(np.percentile(costs, 50)), 2),
        "callback_us_p99": round(float(np.percentile(costs, 99)), 2),
        "cpu_us_per_sample": round(busy / max(samples, 1) * 1e6, 2),
        "cpu_fraction_of_core": round(busy / window, 4),
        "latency_ms_p50": round(float(np.percentile(lat, 50)), 3),
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 3),
        "latency_ms_max": round(float(lat.max()), 3),
        "rejected": sum(bus.stats.rejected.values()) - bus.stats.rejected.get("stale", 0),
    }


def run(args: argparse.Namespace) -> int:
    results = []
    if args.puts:
        if min(args.workers, args.burst, args.members[0]) < 1 or \
                args.workers * args.members[0] > 255:
            sys.exit("bench share --puts: --workers x --members must be 1..255 agents")
        results = [run_puts(args.workers, args.members[0], args.burst, args.rate,
                            args.duration)]
        print(json.dumps(results[0]), flush=True)
    elif args.groups:
        if min(args.groups, args.group_size) < 1 or args.groups * args.group_size > 255:
            sys.exit("bench share: --groups x --group-size must be 1..255 agents (sysids)")
        if not (args.rate > 0.0 and args.duration > 0.0 and args.group_spacing >= 0.0):
            sys.exit("bench share: --rate and --duration must be > 0, --group-spacing >= 0")
        results = compare(args.groups, args.group_size, args.group_spacing, args.rate,
                          args.duration)
        for result in results:
            print(json.dumps(result), flush=True)
    for members in [] if args.groups or args.puts else args.members:
        result = bench_once(members, args.rate, args.duration)
        results.append(result)
        print(json.dumps(result), flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    return 0


def _publisher(port: int, members: int, rate: float, duration: float) -> None:
    """The publisher process: ``members`` agents on one session, each at ``rate`` Hz."""
    zcfg = ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",))
    with open_session(zcfg) as session, SwarmBus(session, SWARM) as bus:
        hosted = [bus.member(sysid) for sysid in range(1, members + 1)]
        time.sleep(1.0)
        print("ready", flush=True)
        period = 1.0 / rate
        start = time.monotonic()
        tick = 0
        while True:
            target = start + tick * period
            if target - start >= duration:
                break
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for member in hosted:
                member.publish(StateRecord(member.sysid, tick, time.time(), (1.0, 2.0, 10.0),
                                           (0.5, 0.0, 0.0), StatusFlags.ARMED, Flavour.PX4,
                                           "OFFBOARD"))
            tick += 1
        time.sleep(0.5)
        print("done", flush=True)


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--publisher":
        _publisher(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]))
    else:
        sys.exit("usage: swarm-bridge bench share ...")
