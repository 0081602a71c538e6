"""``swarm-bridge bench tick``: CPU per agent-tick of hosted agents, in lock step.

The machine running the benchmarks is shared, so wall-clock capacity figures move with
other people's load; the work of one control tick does not. This benchmark:

1. starts ``vehicle-sim`` with ``--n`` ArduPilot vehicles (12 m grid, no boot delay) and
   hosts ``--n`` agents in this process, one Zenoh peer session and one
   :class:`~swarm_bridge.share.bus.SwarmBus` (as a SITL worker), flown by the real host
   loop until every agent flocks (``agent.start = immediately``);
2. stops ``vehicle-sim`` (SIGSTOP) and plays each vehicle's telemetry itself, in lock
   step: per control period, every agent receives the messages its vehicle would send in
   one period at the rates a flying agent has requested
   (:data:`~swarm_bridge.agent.take_control.STREAMS` and ArduPilot's extras,
   ``agent.stream_rate``, then :data:`~swarm_bridge.agent.take_control.IN_FLIGHT_STREAMS`
   and ArduPilot's), with the vehicle's last fix and mode and a boot clock continuous
   with the agent's estimate; then every agent is stepped once,
   in groups of :data:`~swarm_bridge.sitl.worker.BATCH` sharing a
   :class:`~swarm_bridge.agent.batch.LawBatch`, as a worker steps them. The first
   :data:`WARMUP` periods are not counted (the agents brake while the neighbour states
   are stale from the pause between flying up and playing). From N = 100 or so one
   process needs longer than a control period for all its agents' steps: the ticks come
   late, and the agents are told not to brake for it (:data:`LOCK_STEP`), so
   that each tick is a flocking one, with the neighbours a vehicle has in a swarm of N
   (about 140 within ``flock.b = 80`` m on the 12 m grid at N = 200).

Reported: the main thread's CPU time (``time.thread_time``) per agent-tick, spent in the
agents' steps (the playing is not counted), ticks, setpoints sent, brakes; with
``--profile FILE`` a cProfile of the steps too (the top functions printed).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.batch import LawBatch
from swarm_bridge.agent.host import run_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.take_control import IN_FLIGHT_STREAMS, STREAMS, ArduPilotTakeControl
from swarm_bridge.config import Config, load_config
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.ports import free_udp_block
from swarm_bridge.sitl.processes import Child
from swarm_bridge.sitl.worker import BATCH

M = mavlink
SPACING = 12.0
"""m between the vehicles on their grid."""
SETTLED = frozenset({AgentPhase.FLOCKING, AgentPhase.FAILED, AgentPhase.PILOT})
WARMUP = 40
"""Control periods played and stepped before the measured ones (2 s at 20 Hz)."""
LOCK_STEP = {"agent.max_lateness": 1.0e6, "agent.max_age": 60.0,
             "agent.neighbour_timeout": 60.0, "agent.heartbeat_timeout": 60.0,
             "agent.old_neighbour_age": 60.0}
"""The benchmark's agents' limits on lateness (periods) and ages (s): from N = 100 or so,
one process needs longer than a control period to step all its agents, and on a loaded
machine a played period can take a second or more; the agents would brake for late ticks,
stale neighbour states and neighbours older than ``agent.old_neighbour_age`` instead of
flocking (the old-neighbour check itself still runs at every tick). The lock step
measures the work of a flocking tick, not whether one process keeps real time."""
VEHICLES_READY = 60.0
"""s for ``vehicle-sim`` to bind its ports and say so."""


def register(kinds: argparse._SubParsersAction) -> None:
    parser = kinds.add_parser("tick", help="CPU per agent-tick of hosted agents, in lock step")
    parser.add_argument("--config", type=Path, default=Path("configs/spaced.toml"))
    parser.add_argument("--n", type=int, default=40, help="agents (and vehicles)")
    parser.add_argument("--periods", type=int, default=200, help="control periods measured")
    parser.add_argument("--takeoff-timeout", type=float, default=300.0,
                        help="s for every agent to flock before the measurement")
    parser.add_argument("--batch", type=int, nargs="+", default=[BATCH],
                        help=f"agents stepped together sharing one LawBatch (a worker's: "
                             f"{BATCH}); several sizes are measured in turn after one fly-up")
    parser.add_argument("--profile", type=Path, default=None, help="cProfile output file")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-tick"))
    parser.set_defaults(func=run)


class _Sink:
    """A file for a pymavlink encoder whose frames are packed, never written."""

    def write(self, data: bytes) -> None:
        pass


class VehiclePlayer:
    """Plays one vehicle's telemetry to its agent: the messages due in one control period."""

    def __init__(self, agent: Agent, rates: dict[int, float]) -> None:
        link = agent.link
        assert link.fix is not None and agent.sysid is not None
        self.link = link
        self.address = link.master.port.getsockname()
        self.mav = M.MAVLink(_Sink(), srcSystem=agent.sysid, srcComponent=1)
        self.mav.WIRE_PROTOCOL_VERSION = "2.0"
        self.fix = link.fix
        self.heartbeat = (link.mav_type, link.autopilot, link.base_mode, link.custom_mode,
                          link.system_status)
        self.landed = link.landed_state
        self.rates = rates
        self._owed = dict.fromkeys(rates, 0.0)

    def _encoders(self, boot_ms: int) -> dict[int, Callable[[], Any]]:
        mav, fix = self.mav, self.fix
        lat, lon = round(fix.lat * 1e7), round(fix.lon * 1e7)
        return {
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: mav.global_position_int_encode(
                boot_ms, lat, lon, round(fix.alt * 1000), round(fix.relative_alt * 1000),
                0, 0, 0, 0),
            M.MAVLINK_MSG_ID_HEARTBEAT: lambda: mav.heartbeat_encode(*self.heartbeat, 3),
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: mav.extended_sys_state_encode(
                0, self.landed),
            M.MAVLINK_MSG_ID_ATTITUDE: lambda: mav.attitude_encode(boot_ms, 0, 0, 1, 0, 0, 0),
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: mav.local_position_ned_encode(
                boot_ms, 0, 0, -10, 0, 0, 0),
            M.MAVLINK_MSG_ID_SYS_STATUS: lambda: mav.sys_status_encode(
                0x3FFFFFFF, 0x3FFFFFFF, 0x3FFFFFFF, 100, 12000, -1, 90, 0, 0, 0, 0, 0, 0),
            M.MAVLINK_MSG_ID_GPS_RAW_INT: lambda: mav.gps_raw_int_encode(
                boot_ms * 1000, 3, lat, lon, round(fix.alt * 1000), 100, 100, 0, 0, 12),
            M.MAVLINK_MSG_ID_SYSTEM_TIME: lambda: mav.system_time_encode(
                int(time.time() * 1e6), boot_ms),
            M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: lambda: mav.ekf_status_report_encode(
                0x3FF, 0.1, 0.1, 0.1, 0.1, 0.1),
        }

    def play(self, sock: socket.socket, period: float) -> None:
        """Send the messages due in one ``period`` (s), stamped with the vehicle's boot
        clock as the agent estimates it (so the fix is fresh)."""
        offset = self.link._boot_offset or 0.0
        encoders = self._encoders(int((time.time() - offset) * 1000))
        for message_id, rate in self.rates.items():
            self._owed[message_id] += rate * period
            while self._owed[message_id] >= 1.0:
                self._owed[message_id] -= 1.0
                sock.sendto(encoders[message_id]().pack(self.mav), self.address)


def requested_rates(config: Config) -> dict[int, float]:
    """Message id -> Hz that a flying ArduPilot agent of ``config`` has asked its vehicle
    for: the take-off's streams, then the in-flight ones (a default rate is none: Copter's
    SR0_ rates are 0, as vehicle-sim's)."""
    rates = {mid: config.agent.stream_rate if rate is None else rate
             for mid, rate in STREAMS + ArduPilotTakeControl.EXTRA_STREAMS}
    for mid, rate in IN_FLIGHT_STREAMS + ArduPilotTakeControl.IN_FLIGHT:
        rates[mid] = 0.0 if rate is None else rate
    return {mid: rate for mid, rate in rates.items() if rate > 0.0}


def fly_up(agents: list[Agent], timeout: float) -> list[Agent]:
    """Run the host loop until every agent settled (or ``timeout`` s); the flocking ones."""
    stop = threading.Event()
    host = threading.Thread(target=run_agents, args=(agents, stop), name="host")
    host.start()
    end = time.monotonic() + timeout
    while not all(a.phase in SETTLED for a in agents) and time.monotonic() < end:
        time.sleep(0.2)
    stop.set()
    host.join()
    return [a for a in agents if a.phase is AgentPhase.FLOCKING]


def step_all(agents: list[Agent], size: int = BATCH) -> None:
    """Step every agent once, in groups of ``size`` sharing a :class:`LawBatch`."""
    for g in range(0, len(agents), size):
        batch = LawBatch()
        for agent in agents[g:g + size]:
            agent.step(max(time.time(), agent.next_deadline), batch=batch)
        batch.run()


def play_periods(agents: list[Agent], players: list[VehiclePlayer], sock: socket.socket,
                 periods: int, period: float, profile: cProfile.Profile | None,
                 size: int = BATCH) -> float:
    """Play and step ``periods`` control periods of ``period`` s, the agents in groups of
    ``size``; CPU (s) of the steps."""
    cpu = 0.0
    start = time.time()
    for i in range(periods):
        delay = start + i * period - time.time()
        if delay > 0.0:
            time.sleep(delay)
        for player in players:
            player.play(sock, period)
        before = time.thread_time()
        if profile is not None:
            profile.enable()
        step_all(agents, size)
        if profile is not None:
            profile.disable()
        cpu += time.thread_time() - before
    return cpu


def measure(agents: list[Agent], players: list[VehiclePlayer], periods: int, period: float,
            profile: cProfile.Profile | None, size: int = BATCH) -> dict[str, Any]:
    """:data:`WARMUP` periods, then ``periods`` measured, the agents stepped in groups of
    ``size``: CPU (s) of their steps and the counters."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        play_periods(agents, players, sock, WARMUP, period, None, size)
        ticks0 = sum(a.stats.ticks for a in agents)
        sent0 = sum(a.stats.setpoints_sent for a in agents)
        brakes0 = sum(a.stats.brakes for a in agents)
        start = time.time()
        cpu = play_periods(agents, players, sock, periods, period, profile, size)
    finally:
        sock.close()
    ticks = sum(a.stats.ticks for a in agents) - ticks0
    return {"agents": len(agents), "batch": size, "periods": periods, "ticks": ticks,
            "setpoints": sum(a.stats.setpoints_sent for a in agents) - sent0,
            "brakes": sum(a.stats.brakes for a in agents) - brakes0,
            "cpu_s": cpu, "cpu_per_agent_tick_ms": 1000.0 * cpu / ticks if ticks else None,
            "wall_s": time.time() - start}


def bench(config_path: Path, n: int, periods: int, takeoff_timeout: float,
          profile: cProfile.Profile | None = None,
          sizes: Sequence[int] = (BATCH,)) -> dict[str, Any]:
    """Fly ``n`` agents up on ``vehicle-sim``, then measure ``periods`` periods in lock
    step for each group size of ``sizes`` in turn; the counters and CPU of :func:`measure`
    (of the first size; every size's in ``runs``), the rates played, the load average."""
    config = load_config(config_path, {"swarm.n": n, "agent.start": "immediately",
                                       **LOCK_STEP})
    base = free_udp_block(n)
    vehicles = Child("vehicle-sim", [sys.executable, "-m", "vehicle_sim", "--count", str(n),
                                     "--base-port", str(base), "--spacing", f"{SPACING:g}",
                                     "--boot-time", "0"])
    # bound before the agents' sockets take ephemeral ports, some of which may lie in the block
    vehicles.wait_for_line("vehicle-sim ready", VEHICLES_READY)
    zenoh = msgspec.structs.replace(config.zenoh, mode="peer", connect=(), listen=(),
                                    multicast_scouting=False)
    session = open_session(zenoh)
    bus = SwarmBus(session, config.swarm.id, config.zenoh.prefix)
    agents: list[Agent] = []
    try:
        law = Agent.build_law(config)
        agents = [Agent.connect(config, f"udpout:127.0.0.1:{base + k}", bus, sysid=k + 1,
                                law=law) for k in range(n)]
        flying = fly_up(agents, takeoff_timeout)
        vehicles.proc.send_signal(signal.SIGSTOP)
        rates = requested_rates(config)
        players = [VehiclePlayer(a, rates) for a in flying]
        runs = [measure(flying, players, periods, 1.0 / config.agent.rate, profile, size)
                for size in sizes]
        result = dict(runs[0], runs=runs)
        result.update(n=n, flocking=len(flying),
                      rates_hz={M.mavlink_map[m].msgname: r for m, r in rates.items()},
                      load_average=os.getloadavg()[0])
        return result
    finally:
        vehicles.stop(grace=0.0)
        for agent in agents:
            agent.link.close()
        bus.close()
        session.close()


def run(args: argparse.Namespace) -> int:
    profile = cProfile.Profile() if args.profile is not None else None
    if min(args.batch) < 1:
        raise SystemExit(f"--batch must be >= 1, got {args.batch}")
    result = bench(args.config, args.n, args.periods, args.takeoff_timeout, profile, args.batch)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tick.json").write_text(json.dumps(result, indent=2) + "\n")
    for run_ in result["runs"]:
        per_tick = run_["cpu_per_agent_tick_ms"]
        print(f"{result['flocking']} of {result['n']} agents flocking; {run_['ticks']} ticks, "
              f"{run_['setpoints']} setpoints, {run_['brakes']} brakes in "
              f"{run_['periods']} periods, batches of {run_['batch']}; CPU per agent-tick "
              f"{'n/a' if per_tick is None else f'{per_tick:.3f} ms'} "
              f"(load average {result['load_average']:.1f})")
    print(f"rates played {result['rates_hz']}")
    if profile is not None:
        profile.dump_stats(args.profile)
        pstats.Stats(str(args.profile)).sort_stats("cumulative").print_stats(30)
    return 0 if result["flocking"] else 1
