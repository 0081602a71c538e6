"""``swarm-bridge bench share --puts``: the CPU of a SITL worker's state puts and receptions.

Wired as ``swarm-bridge sitl`` wires a run: this process is the embedded router, with a
bus read at ``rate`` Hz (the recorder's); ``--workers W`` worker processes, each a Zenoh
client of the router's loopback port hosting ``--members M`` agents with one bus. Every
agent publishes its state at ``rate`` Hz, the agents of a worker in bursts of ``--burst``
(the agents a worker steps together), each burst after a read of its bus (``table()``, as
the first agent of a batch reads it).

Reported per run, in the window of ``duration`` s (CPU times: the machine's load moves them
little; say the load anyway):

- worker CPU per put: each worker process's CPU time (all threads: its Python thread,
  Zenoh's rx/tx threads) over the puts it made; each put comes with ``W`` receptions
  (its own, by the session's local delivery, and the other workers');
- put call: the calling thread's CPU time inside ``Publisher.put`` (with the state's
  encoding), per put;
- threads: each worker thread's CPU per put, by thread name (``python`` the agents' own);
- router cores: this process's CPU time over the window (routing, and its bus's reads).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from swarm_bridge.bench.children import kill_left, results_of
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import Flavour, StateRecord, StatusFlags
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.ports import free_tcp_port

SWARM = "bench"


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def thread_times() -> dict[int, tuple[str, float]]:
    """This process's threads: id -> (name, CPU s)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            stat = Path(f"/proc/self/task/{tid}/stat").read_text()
        except OSError:  # the thread ended
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        out[int(tid)] = (stat[stat.index("(") + 1:stat.rindex(")")],
                         (int(fields[11]) + int(fields[12])) / tick)
    return out


def run_puts(workers: int, members: int, burst: int, rate: float,
             duration: float) -> dict[str, Any]:
    """One run; the measured numbers (units in the key names)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    zcfg = ZenohConfig(mode="router", listen=(endpoint,))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    with open_session(zcfg) as session, SwarmBus(session, SWARM) as bus:
        procs = [subprocess.Popen(
            [sys.executable, "-m", "swarm_bridge.bench.share_puts", endpoint,
             json.dumps({"first": 1 + w * members, "members": members, "burst": burst,
                         "rate": rate, "duration": duration})],
            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for w in range(workers)]
        try:
            for proc in procs:
                assert proc.stdout is not None
                proc.stdout.readline()  # "ready": members declared
            time.sleep(1.0)
            c0, t0 = _cpu(), time.monotonic()
            for proc in procs:
                assert proc.stdin is not None
                proc.stdin.write("go\n")
                proc.stdin.flush()
            while time.monotonic() - t0 < duration:
                bus.table()
                time.sleep(1.0 / rate)
            c1, t1 = _cpu(), time.monotonic()
            results = results_of(procs)
        finally:
            kill_left(procs)
    return {"workers": workers, "members": members, "burst": burst, "rate_hz": rate,
            "load_1min": round(os.getloadavg()[0], 2),
            "worker_cpu_us_per_put": [r["cpu_us_per_put"] for r in results],
            "put_call_cpu_us": [r["put_call_cpu_us"] for r in results],
            "worker_cores": [r["cores"] for r in results],
            "worker_threads_us_per_put": [r["threads_us_per_put"] for r in results],
            "receptions_per_put": [r["receptions_per_put"] for r in results],
            "router_cores": round((c1 - c0) / (t1 - t0), 4)}


def _worker(endpoint: str, spec: dict[str, Any]) -> None:
    """A worker process: its members publish in bursts, each after a read of its bus."""
    zcfg = ZenohConfig(mode="client", connect=(endpoint,))
    first, count, burst = spec["first"], spec["members"], spec["burst"]
    with open_session(zcfg) as session, SwarmBus(session, SWARM) as bus:
        hosted = [bus.member(sysid) for sysid in range(first, first + count)]
        time.sleep(1.0)
        print("ready", flush=True)
        sys.stdin.readline()
        groups = [hosted[k:k + burst] for k in range(0, count, burst)]
        period = 1.0 / spec["rate"]
        puts, put_cpu, received = 0, 0.0, bus.stats.received
        threads, c0 = thread_times(), _cpu()
        start = time.monotonic()
        tick = 0
        while time.monotonic() - start < spec["duration"]:
            for g, group in enumerate(groups):
                delay = start + (tick + g / len(groups)) * period - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
                bus.table()
                now = time.time()
                records = [StateRecord(m.sysid, tick, now, (1.0, 2.0, 10.0), (0.5, 0.0, 0.0),
                                       StatusFlags.ARMED, Flavour.ARDUPILOT, "GUIDED")
                           for m in group]
                begun = time.thread_time()
                for member, record in zip(group, records, strict=True):
                    member.publish(record)
                put_cpu += time.thread_time() - begun
                puts += len(group)
            tick += 1
        elapsed, cpu = time.monotonic() - start, _cpu() - c0
        by_name: dict[str, float] = {}
        for tid, (name, spent) in thread_times().items():
            by_name[name] = by_name.get(name, 0.0) + spent - threads.get(tid, (name, 0.0))[1]
        print(json.dumps({
            "cpu_us_per_put": round(cpu / puts * 1e6, 2),
            "put_call_cpu_us": round(put_cpu / puts * 1e6, 2),
            "cores": round(cpu / elapsed, 4),
            "receptions_per_put": round((bus.stats.received - received) / puts, 2),
            "threads_us_per_put": {name: round(spent / puts * 1e6, 1)
                                   for name, spent in sorted(by_name.items(),
                                                             key=lambda kv: -kv[1])
                                   if spent > 0.0}}), flush=True)
        for member in hosted:
            member.close()


if __name__ == "__main__":
    _worker(sys.argv[1], json.loads(sys.argv[2]))
