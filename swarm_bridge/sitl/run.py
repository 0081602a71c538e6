"""The SITL orchestrator: vehicles, router, workers and recorder for one run.

Order of a run: draw or read the initial states; start ``vehicle-sim`` (one process per
flavour), or with ``sitl.vehicles = arducopter | px4`` one real firmware process per
vehicle (:mod:`swarm_bridge.sitl.firmware`: free instance numbers and ports, working
directories under ``<out>/firmware``, tlogs from an observer link,
:mod:`swarm_bridge.sitl.tlog_tap`), with every vehicle's home at its initial position in
the swarm frame; open the
embedded Zenoh router on a free loopback port; start the workers (each hosts a slice of
the agents, which take off and wait); when every agent is airborne send ``start`` and
record for ``sim.duration`` seconds (with ``--rerun*`` also streaming every sample to
Rerun, :class:`~swarm_bridge.sitl.live.RerunFeed`); send ``hold``; tear everything down
(SIGTERM, then SIGKILL) whatever happened, also when the ``hold`` itself fails; write
the outputs. In a 3-D flock each vehicle takes off to its initial altitude.

A joined run (``sitl.join`` = the endpoint of the swarm's router) is one part of a swarm
spread over several machines. It opens no router: its recorder and workers connect to
the endpoint as Zenoh clients. When its own agents are airborne it waits for the swarm's
``start`` (from ``swarm-bridge command start`` or any other sender on the swarm's
command key), or for its agents to join a flock already flying, and never sends a
swarm command itself (no ``start``, no ``hold``: each agent leaves its own vehicle in a
safe mode when it stops). What it writes: ``trajectory.csv`` holds its own vehicles;
the recorder samples every member it sees on Zenoh when the flight begins (its own and
the other parts'), and ``swarm-trajectory.csv``, ``metrics.json`` and the plots are over
that whole swarm. ``sitl.json`` stays about its own vehicles, and gives the sysids of
both sets and the UNIX time of t = 0, so the parts' files can be put side by side.

With ``secure`` (``swarm-bridge sitl --secure``) the run first makes its keys in
``DIR/keys`` (:func:`swarm_bridge.keys.init.init_keys`): the router listens on
``tls/127.0.0.1:<port>`` with mutual TLS and the access rules, each worker joins as its
``host-<k>`` identity (allowed only its own agents' keys), and every vehicle and agent
signs MAVLink with that vehicle's ``mavlink-<sysid>.key``.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import zenoh
from rich.console import Console
from rich.live import Live

from swarm_bridge.config import Config
from swarm_bridge.frames import SwarmFrame
from swarm_bridge.keys.init import KeySet, TlsEndpoint, init_keys
from swarm_bridge.metrics import Metrics, flock_metrics
from swarm_bridge.plots import plot_series, plot_snapshots
from swarm_bridge.report import write_metrics_json, write_trajectory_csv
from swarm_bridge.rerun_live import RerunTarget, open_flock_log
from swarm_bridge.rerun_log import FlockLog
from swarm_bridge.scenario import write_initial_csv
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import StatusFlags
from swarm_bridge.share.keys import command_key
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.firmware import FirmwareFleet, Home, start_firmware
from swarm_bridge.sitl.live import RerunFeed, WorkerTelemetry, status_table
from swarm_bridge.sitl.ports import free_tcp_port, free_udp_block
from swarm_bridge.sitl.processes import Child, ChildFailedError, cpu_seconds, stop_all
from swarm_bridge.sitl.recorder import Recorder, Recording, all_flagged
from swarm_bridge.sitl.tlog_tap import TlogTaps
from swarm_bridge.sitl.vehicle_params import check_vehicle_params
from swarm_bridge.sitl.worker import TRACEBACK_SIGNAL, WORKER_GRACE
from swarm_bridge.sitl.zenoh_sessions import (
    check_run_zenoh,
    client_session_config,
    router_session_config,
)

READY_TIMEOUT = 60.0
"""s for vehicle-sim and the workers to print their ready lines."""
READY_PHASE = "READY"
"""The agent phase in which a vehicle is airborne at altitude and waits for ``start``."""
FLOCKING_PHASE = "FLOCKING"
"""The agent phase of a vehicle that flies the flock law."""
LIVE_PERIOD = 0.5
"""s between two refreshes of the live view."""
SETTLE = 1.5
"""s the vehicles run on after the agents stopped, so every tlog ends with the final mode."""


@dataclass(frozen=True)
class Fleet:
    """The vehicles of one ``vehicle-sim`` process: a flavour and consecutive sysids."""

    flavour: str
    sysids: list[int]
    base_port: int


@dataclass(frozen=True)
class FlightView:
    """What an observer of a run (:class:`SitlRun` ``observer``) sees during the flight:
    called every live period while the swarm flocks, and once more (``final``) when the
    flight ends, before anything is torn down."""

    elapsed: float
    """s since t = 0 of the recording."""
    children: list[Child]
    """The run's child processes (vehicles, workers)."""
    bus: SwarmBus
    """The run's own swarm bus (the recorder's)."""
    telemetry: WorkerTelemetry
    """The workers' latest statistics."""
    final: bool


@dataclass(frozen=True)
class SitlResult:
    """What a run produced: the recording, its metrics and the capacity statistics."""

    recording: Recording
    metrics: Metrics
    capacity: dict[str, Any]


def plan_fleets(sysids: np.ndarray, flavour: str) -> list[tuple[str, list[int]]]:
    """Split the vehicles into per-flavour runs of consecutive sysids.

    ``mixed`` gives the first half ArduPilot and the second half PX4.
    """
    ids = [int(s) for s in sysids]
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise ValueError(f"sitl needs consecutive sysids in the initial states, got {ids}")
    if flavour != "mixed":
        return [(flavour, ids)]
    half = (len(ids) + 1) // 2
    return [(f, part) for f, part in (("ardupilot", ids[:half]), ("px4", ids[half:])) if part]


def worker_slices(count: int, workers: int) -> list[range]:
    """Contiguous slices of ``count`` agents over at most ``workers`` processes."""
    workers = max(1, min(workers, count))
    bounds = np.linspace(0, count, workers + 1).round().astype(int)
    return [range(bounds[k], bounds[k + 1]) for k in range(workers)]


def write_positions_csv(path: Path, sysids: list[int], positions: np.ndarray) -> None:
    """vehicle-sim's ``--positions`` file: ENU home offsets (m) from the swarm origin."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["sysid", "x", "y"])
        for sysid, p in zip(sysids, positions, strict=True):
            writer.writerow([sysid, f"{p[0]:.3f}", f"{p[1]:.3f}"])


def percentiles(samples: list[float], qs: tuple[float, ...] = (50.0, 99.0)) -> list[float | None]:
    """Percentiles of a list of samples, ``None`` for an empty one."""
    if not samples:
        return [None for _ in qs]
    return [float(v) for v in np.percentile(np.asarray(samples), qs)]


class SitlRun:
    """One SITL run; use :meth:`run` (it always tears down what it started)."""

    def __init__(self, config: Config, config_path: Path, overrides: dict[str, Any],
                 sysids: np.ndarray, initial: np.ndarray, out: Path, *, seed: int | None,
                 console: Console | None = None, live: bool = True,
                 secure: bool = False, rerun: RerunTarget | None = None,
                 observer: Callable[[FlightView], None] | None = None) -> None:
        self.config = config
        self.config_path = config_path
        self.overrides = {k: v for k, v in overrides.items() if v is not None}
        self.sysids = sysids
        self.initial = initial
        self.seed = seed
        self.out = out
        self.console = console or Console(stderr=True)
        self.live = live
        self.children: list[Child] = []
        self.fleets: list[Fleet] = []
        self.firmware: FirmwareFleet | None = None
        self.taps: TlogTaps | None = None
        self.stats_paths: list[Path] = []
        self.live_counters: list[dict[str, Any]] = []
        """The workers' last live statistics (their agents' counters), kept at the
        teardown for a worker whose final statistics do not come back."""
        self._recorder: Recorder | None = None
        self.join = config.sitl.join or None
        """The swarm router's endpoint of a joined run, else ``None`` (own router)."""
        self.secure = secure
        self.keys: KeySet | None = None
        self.observer = observer
        self.rerun = rerun if rerun is not None and rerun.wanted else None
        """Where the live Rerun stream of the flight goes (``--rerun*``), or None."""
        self._feed: RerunFeed | None = None
        self._launched = 0.0  # monotonic s: when run() began
        self.launch_time: float | None = None
        """s from :meth:`run` beginning to every vehicle airborne and ``start`` sent (or,
        in a joined run, the swarm's start seen)."""

    # ------------------------------------------------------------------ starting parts
    def _check_vehicle_params(self) -> None:
        """Refuse unknown ``sitl.vehicle_params`` names before any process starts (the
        firmware judges its own parameters)."""
        if self.config.sitl.vehicles != "sim":
            return
        source = ("command line" if "sitl.vehicle_params" in self.overrides
                  else self.config.source)
        flavours = [f for f, _ in plan_fleets(self.sysids, self.config.sitl.flavour)]
        check_vehicle_params(self.config.sitl.vehicle_params, flavours, source)

    def _start_vehicles(self) -> None:
        if self.config.sitl.vehicles != "sim":
            self._start_firmware()
            return
        origin = ",".join(f"{v:.9g}" for v in self.config.swarm.origin)
        index = {int(s): k for k, s in enumerate(self.sysids)}
        for flavour, ids in plan_fleets(self.sysids, self.config.sitl.flavour):
            base = free_udp_block(len(ids))
            positions = self.initial[[index[s] for s in ids], :2]
            csv_path = self.out / f"vehicles-{flavour}.csv"
            write_positions_csv(csv_path, ids, positions)
            argv = [sys.executable, "-m", "vehicle_sim", "--count", str(len(ids)),
                    "--base-port", str(base), "--sysid-base", str(ids[0]),
                    "--flavour", flavour, f"--home={origin}", "--positions", str(csv_path),
                    "--seed", str(self.config.swarm.seed)]
            if self.config.sitl.tlogs:
                argv += ["--tlog-dir", str(self.out / "tlogs")]
            for param in self.config.sitl.vehicle_params:
                argv += ["--param", param]
            if not any(p.split("=")[0].strip().upper() == "SIM_BOOT_TIME"
                       for p in self.config.sitl.vehicle_params):
                argv += ["--boot-time", f"{self.config.sitl.boot_time:g}"]
            if self.keys is not None:
                argv += ["--signing-key", str(self.keys.directory / "mavlink-{sysid}.key")]
            child = Child(f"vehicle-sim ({flavour})", argv, self.out / f"vehicle-sim-{flavour}.log")
            self.children.append(child)
            child.wait_for_line("vehicle-sim ready", READY_TIMEOUT)
            self.fleets.append(Fleet(flavour, ids, base))

    def _worker_count(self) -> int:
        return self.config.sitl.workers or os.cpu_count() or 1

    def _make_keys(self) -> KeySet:
        """Keys for this run in ``DIR/keys``: one host identity per worker."""
        ordered = [s for _, ids in plan_fleets(self.sysids, self.config.sitl.flavour)
                   for s in ids]
        hosts = {k: [ordered[i] for i in part]
                 for k, part in enumerate(worker_slices(len(ordered), self._worker_count()))}
        return init_keys(self.out / "keys", swarm=self.config.swarm.id, agents=sorted(ordered),
                         operators=1, prefix=self.config.zenoh.prefix, hosts=hosts,
                         router=TlsEndpoint("127.0.0.1", free_tcp_port()))

    def _start_firmware(self) -> None:
        """One firmware process per vehicle, homed at its initial position (ENU x, y, on
        the ground at the origin's altitude). PX4's sysid is its instance number + 1, so
        a PX4 run takes the firmware's sysids for its vehicles."""
        cfg = self.config.sitl
        frame = SwarmFrame.from_origin(self.config.swarm.origin)
        homes = [Home(*frame.to_geodetic(np.array([p[0], p[1], 0.0]))) for p in self.initial]
        params = {}
        for item in cfg.vehicle_params:
            name, value = item.split("=", 1)
            params[name.strip()] = float(value)
        sysids = [int(s) for s in self.sysids] if cfg.vehicles == "arducopter" else None
        fleet = self.firmware = start_firmware(cfg.vehicles, homes, self.out / "firmware",
                                               binary=cfg.firmware or None, sysids=sysids,
                                               params=params)
        self.children.extend(v.child for v in fleet.vehicles)
        self.sysids = np.array([v.sysid for v in fleet.vehicles])
        if cfg.tlogs:
            self.taps = TlogTaps([(v.sysid, v.observer) for v in fleet.vehicles],
                                 self.out / "tlogs")

    def _vehicle_links(self) -> list[dict[str, Any]]:
        """Each vehicle's sysid and the pymavlink connection string its agent flies with;
        in a 3-D flock also its take-off ``altitude`` (m, ENU up): its initial altitude,
        so that the flock starts spread in altitude as drawn."""
        if self.firmware is not None:
            links = [{"sysid": v.sysid, "connection": v.connection}
                     for v in self.firmware.vehicles]
            rows = list(range(len(links)))  # one firmware vehicle per initial state, in order
        else:
            index = {int(s): k for k, s in enumerate(self.sysids)}
            links = [{"sysid": s, "connection": f"udpout:127.0.0.1:{fleet.base_port + k}"}
                     for fleet in self.fleets for k, s in enumerate(fleet.sysids)]
            rows = [index[link["sysid"]] for link in links]
        if self.config.swarm.dim == 3:
            for link, row in zip(links, rows, strict=True):
                link["altitude"] = float(self.initial[row, 2])
        return links

    def _open_session(self) -> tuple[zenoh.Session, str]:
        """The recorder's session and the endpoint the workers connect to: the embedded
        loopback router (on mTLS with the access rules in a secure run), or a client of
        the swarm's router in a joined run."""
        if self.join is not None:
            return open_session(client_session_config(self.config.zenoh, self.join)), self.join
        if self.keys is not None:
            zcfg = msgspec.structs.replace(self.config.zenoh, mode="router",
                                           config=str(self.keys.router), listen=(),
                                           connect=(), multicast_scouting=False)
            return open_session(zcfg), ""
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        return open_session(router_session_config(self.config.zenoh, endpoint)), endpoint

    def _start_workers(self, router: str) -> None:
        vehicles = self._vehicle_links()
        count = self._worker_count()
        workers_dir = self.out / "workers"
        workers_dir.mkdir(exist_ok=True)
        # the agents wait for the recorder's ``start``, so that runs are repeatable
        overrides = {**self.overrides, "agent.start": "command"}
        slices = worker_slices(len(vehicles), count)
        for k, part in enumerate(slices):
            stats = workers_dir / f"worker-{k}.json"
            spec = {"index": k, "workers": len(slices), "config": str(self.config_path),
                    "overrides": overrides,
                    "router": router, "vehicles": [vehicles[i] for i in part],
                    "stats": str(stats)}
            if self.keys is not None:
                spec["zenoh_config"] = str(self.keys.hosts[k])
                spec["signing_keys"] = {str(v["sysid"]): str(self.keys.mavlink[v["sysid"]])
                                        for v in spec["vehicles"]}
            elif self.join is not None:
                spec["zenoh_config"] = self.config.zenoh.config
            spec_path = workers_dir / f"worker-{k}.spec.json"
            spec_path.write_text(json.dumps(spec, indent=2))
            child = Child(f"worker {k}", [sys.executable, "-m", "swarm_bridge.sitl.worker",
                                          str(spec_path)], workers_dir / f"worker-{k}.log")
            self.children.append(child)
            self.stats_paths.append(stats)
        for child in self.children:
            if child.name.startswith("worker"):
                child.wait_for_line("worker", READY_TIMEOUT)

    def _check_children(self) -> None:
        for child in self.children:
            if not child.running():
                raise ChildFailedError(child.describe(f"exited with code {child.proc.returncode}"))

    # ---------------------------------------------------------------------- the run
    def run(self) -> SitlResult:
        """Fly the run; raises :class:`ChildFailedError` or ``TimeoutError`` on failure, and
        :class:`~swarm_bridge.errors.ConfigError` for a vehicle parameter that the simulated
        vehicle does not have."""
        self._launched = time.monotonic()
        self._check_vehicle_params()
        check_run_zenoh(self.config, secure=self.secure, source=self.config.source)
        self.out.mkdir(parents=True, exist_ok=True)
        session = bus = telemetry = rerun_log = None
        try:
            if self.rerun is not None:  # a viewer that cannot be reached fails the run first
                flock = self.config.flock
                rerun_log = open_flock_log(
                    self.rerun, c=flock.c, obstacles=self.config.obstacles,
                    destination=None if flock.destination is None
                    else np.asarray(flock.destination, dtype=float))
            if self.secure:
                self.keys = self._make_keys()
            session, router = self._open_session()
            bus = SwarmBus(session, self.config.swarm.id, self.config.zenoh.prefix)
            telemetry = WorkerTelemetry(
                session, f"{self.config.zenoh.prefix}/{self.config.swarm.id}/sitl/worker/*")
            self._start_vehicles()
            write_initial_csv(self.out / "initial.csv", self.sysids, self.initial,
                              self.config.swarm.dim)
            self._start_workers(router)
            recording, cpu = self._fly(bus, telemetry, rerun_log)
        except BaseException:  # Ctrl-C or a crashed part: keep what was recorded, then fail
            self._keep_partial()
            raise
        finally:
            try:
                if bus is not None and self.join is None:
                    self._send_hold(bus)
            finally:
                self._teardown()
                if self._feed is not None:
                    self._feed.finish()
                if rerun_log is not None:
                    rerun_log.close()
                if telemetry is not None:
                    self.live_counters = telemetry.workers()
                    telemetry.close()
                if bus is not None:
                    bus.close()
                if session is not None:
                    session.close()
        return self._results(recording, cpu)

    def _send_hold(self, bus: SwarmBus) -> None:
        """Hold the swarm before the agents stop; a failure is reported, never raised, so
        that the teardown after it always runs."""
        try:
            bus.send_command("hold")
        except Exception as exc:  # a closed or broken Zenoh session: stop the agents anyway
            self.console.print(f"sitl: could not send hold ({type(exc).__name__}: {exc}); "
                               "stopping the agents, which leave their vehicles safe")

    def _fly(self, bus: SwarmBus, telemetry: WorkerTelemetry,
             rerun_log: FlockLog | None) -> tuple[Recording, dict]:
        sysids = [int(s) for s in self.sysids]
        cfg = self.config
        recorder: Recorder | None = None

        def view(phase: str, elapsed: float) -> Any:
            return status_table(
                phase=phase, elapsed=elapsed, duration=cfg.sim.duration, expected=len(sysids),
                members=len(bus.members() & set(sysids)),
                sample=None if recorder is None else recorder.latest_sample(),
                dim=cfg.swarm.dim, d=cfg.flock.d, c=cfg.flock.c,
                agents=[a for a in telemetry.agents() if a.get("sysid") in sysids],
                rejected=sum(bus.stats.rejected.values()))

        live = (Live(view("taking off", 0.0), console=self.console, auto_refresh=False,
                     redirect_stdout=False, redirect_stderr=False)
                if self.live else contextlib.nullcontext())
        with live:
            refresh: Callable[[str, float], None] = (
                (lambda phase, t: live.update(view(phase, t), refresh=True)) if self.live
                else (lambda phase, t: None))
            # a joined run's agents may already fly a flock the swarm started without them
            ready = {READY_PHASE, FLOCKING_PHASE} if self.join else {READY_PHASE}
            deadline = time.monotonic() + cfg.sitl.takeoff_timeout
            while not (all_flagged(bus, sysids, StatusFlags.AIRBORNE)
                       and telemetry.phases(sysids) <= ready):
                self._check_children()
                if time.monotonic() > deadline:
                    phases = telemetry.agent_phases()
                    waiting = {s: phases.get(s, "unreported") for s in sysids
                               if phases.get(s) != READY_PHASE}
                    raise TimeoutError(f"agents not airborne and ready after "
                                       f"{cfg.sitl.takeoff_timeout:g} s (sitl.takeoff_timeout):"
                                       f" {waiting}")
                refresh("taking off", 0.0)
                time.sleep(LIVE_PERIOD)
            if self.join is None:
                swarm, t0 = sysids, None
            else:
                t0 = self._wait_for_start(bus, telemetry,
                                          lambda: refresh("waiting for start", 0.0))
                swarm = sorted(set(sysids) | bus.members())
            cpu_start = self._cpu_sample()
            recorder = self._recorder = Recorder(bus, swarm, cfg.sim.sample_rate)
            recorder.start(t0)
            if rerun_log is not None:
                self._feed = RerunFeed(recorder, rerun_log)
                self._feed.start()
            if self.join is None:
                bus.send_command("start")
                begun = "start sent"
            else:
                begun = f"the swarm started, {len(swarm)} members"
            self.launch_time = time.monotonic() - self._launched
            if not self.live:
                self.console.print(f"sitl: {len(sysids)} vehicles airborne, {begun} "
                                   f"{self.launch_time:.1f} s after launch; "
                                   f"flocking for {cfg.sim.duration:g} s")
            measured = time.monotonic()
            started = measured - (time.time() - recorder.start_time)
            while (elapsed := time.monotonic() - started) < cfg.sim.duration:
                self._check_children()
                refresh("flocking", elapsed)
                self._observe(bus, telemetry, elapsed, final=False)
                time.sleep(min(LIVE_PERIOD, max(cfg.sim.duration - elapsed, 0.0)))
            self._observe(bus, telemetry, time.monotonic() - started, final=True)
            recording = recorder.stop()
            if self._feed is not None:
                self._feed.finish()
            cpu_end = self._cpu_sample()
            refresh("done", cfg.sim.duration)
        wall = time.monotonic() - measured
        cpu = {name: (cpu_end[name] - cpu_start[name]) / wall
               for name in cpu_start if name in cpu_end}
        return recording, cpu

    def _observe(self, bus: SwarmBus, telemetry: WorkerTelemetry, elapsed: float, *,
                 final: bool) -> None:
        if self.observer is not None:
            self.observer(FlightView(elapsed, list(self.children), bus, telemetry, final))

    def _wait_for_start(self, bus: SwarmBus, telemetry: WorkerTelemetry,
                        refresh: Callable[[], None]) -> float:
        """Block until the swarm has started: a ``start`` on the swarm's command key since
        this run began, or one of its own agents flying the flock (it joined a flock
        already flying). No timeout: the operator decides; Ctrl-C ends the wait.

        Returns t = 0 of the recording (UNIX s): when the ``start`` was sent (its sender's
        clock; a lossy link may deliver it seconds later), or when this part's vehicles were
        ready if it was sent before, or now for a flock joined without one.
        """
        ready = time.time()
        sysids = [int(s) for s in self.sysids]
        key = command_key(self.config.zenoh.prefix, self.config.swarm.id)
        if not self.live:
            self.console.print(
                f"sitl: {len(sysids)} vehicles airborne (sysids {sysids[0]}..{sysids[-1]}), "
                f"waiting for start on {key} (swarm-bridge command start --zenoh-connect "
                f"{self.join})")
        while True:
            starts = [c.time for c in bus.commands_since(0)[0] if c.kind == "start"]
            if starts:
                return max(starts[0], ready)
            if FLOCKING_PHASE in telemetry.phases(sysids):
                return time.time()
            self._check_children()
            refresh()
            time.sleep(LIVE_PERIOD)

    def _keep_partial(self) -> None:
        """Write the flight recorded so far to ``trajectory.csv`` (a run cut short)."""
        if self._recorder is None or not self._recorder.started:
            return
        recording = self._recorder.stop()
        if recording.times.size == 0:
            return
        self._write_trajectories(recording)
        self.console.print(f"sitl: stopped after {recording.times[-1]:.1f} s of flocking; "
                           f"kept in {self.out / 'trajectory.csv'}")

    def _cpu_sample(self) -> dict[str, float]:
        out = {}
        for child in self.children:
            used = cpu_seconds(child.pid)
            if used is not None:
                out[child.name] = used
        return out

    def _teardown(self) -> None:
        workers = [c for c in self.children if c.name.startswith("worker")]
        others = [c for c in self.children if c not in workers]
        # agents first: they leave their vehicles in a safe mode
        stop_all(workers, grace=WORKER_GRACE, dump=TRACEBACK_SIGNAL)
        if workers and any(c.running() for c in others):
            time.sleep(SETTLE)  # let the vehicles report (and log) the mode they were left in
        if self.taps is not None:
            self.taps.close()
        stop_all(others, grace=5.0)
        if self.firmware is not None:
            self.firmware.release()

    # ----------------------------------------------------------------------- outputs
    def _results(self, recording: Recording, cpu: dict[str, float]) -> SitlResult:
        cfg = self.config
        dim = cfg.swarm.dim
        if recording.times.size == 0:
            raise RuntimeError("the recorder got no complete sample of the swarm")
        states = recording.states
        flock_states = (np.concatenate([states[..., :2], states[..., 3:5]], axis=-1)
                        if dim == 2 else states)
        destination = None if cfg.flock.destination is None else list(cfg.flock.destination)
        metrics = flock_metrics(cfg.flock, dim, recording.times, flock_states, self.seed,
                                cfg.obstacles)
        self._write_trajectories(recording)
        write_metrics_json(self.out / "metrics.json", metrics)
        plot_snapshots(self.out / "snapshots.png", recording.times, flock_states, c=cfg.flock.c,
                       destination=destination, obstacles=cfg.obstacles,
                       title=f"sitl {cfg.flock.strategy}: N = {metrics.n}, d = {cfg.flock.d:g} m")
        plot_series(self.out / "series.png", recording.times, flock_states, dim=dim,
                    d=cfg.flock.d, c=cfg.flock.c)
        capacity = self._capacity(recording, cpu)
        (self.out / "sitl.json").write_text(json.dumps(capacity, indent=2) + "\n")
        return SitlResult(recording, metrics, capacity)

    def _live_counters(self, index: int) -> dict[str, Any] | None:
        """Worker ``index``'s last live statistics, if it hosted only this run's vehicles."""
        own = {int(s) for s in self.sysids}
        for data in self.live_counters:
            if data.get("worker") == index and data.get("agents") and all(
                    int(a["sysid"]) in own for a in data["agents"]):
                return data
        return None

    def _write_trajectories(self, recording: Recording) -> None:
        """``trajectory.csv`` of this run's own vehicles and, in a joined run, also
        ``swarm-trajectory.csv`` of every member it recorded."""
        own = np.isin(recording.sysids, self.sysids)
        write_trajectory_csv(self.out / "trajectory.csv", recording.times,
                             recording.sysids[own], recording.states[:, own])
        if self.join is not None:
            write_trajectory_csv(self.out / "swarm-trajectory.csv", recording.times,
                                 recording.sysids, recording.states)

    def _capacity(self, recording: Recording, cpu: dict[str, float]) -> dict[str, Any]:
        agents: list[dict[str, Any]] = []
        lateness: list[float] = []
        ages: list[float] = []
        silent: list[int] = []
        for k, path in enumerate(self.stats_paths):
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                silent.append(k)
                data = self._live_counters(k)
                self.console.print(f"sitl: worker {k} left no statistics ({exc}); "
                                   + ("its agents' last live counters stand in, without "
                                      "samples" if data else "its agents are not counted")
                                   + f"; see {path.with_suffix('.log')}")
                if data is None:
                    continue
            agents.extend(data["agents"])
            lateness.extend(data.get("lateness", []))
            ages.extend(data.get("neighbour_ages", []))
        ticks = sum(a["ticks"] for a in agents)
        late = sum(a["late_ticks"] for a in agents)
        missed = sum(a.get("missed_ticks", 0) for a in agents)
        brakes: dict[str, int] = {}
        for agent in agents:
            for cause, count in agent.get("brakes", {}).items():
                brakes[cause] = brakes.get(cause, 0) + int(count)
        n = len(self.sysids)
        worker_cpu = sum(v for k, v in cpu.items() if k.startswith("worker"))
        vehicle_cpu = sum(v for k, v in cpu.items() if not k.startswith("worker"))
        age_p50, age_p99 = percentiles(ages)
        late_p50, late_p99 = percentiles(lateness)
        return {
            "n": n,
            "sysids": [int(s) for s in self.sysids],
            "joined": self.join,
            "swarm_sysids": [int(s) for s in recording.sysids],
            "start_time": recording.start,
            "launch_s": self.launch_time,
            "agents_reporting": len(agents),
            # workers whose final statistics did not come back (their last live counters
            # used instead, where the recorder had them)
            "workers_without_statistics": silent,
            "ticks": ticks,
            "late_ticks": late,
            "missed_ticks": missed,
            # a deadline the loop skipped altogether counts as a late tick
            "on_time_fraction": None if ticks == 0 else 1.0 - (late + missed) / (ticks + missed),
            # brakes begun by cause (stale-neighbours, stale-own-fix, late-tick,
            # old-neighbour), and the zero-velocity setpoints sent while braking through the
            # autopilot
            "brakes": brakes,
            "brake_setpoints": sum(int(a.get("brake_setpoints", 0)) for a in agents),
            "tick_lateness_p50_s": late_p50,
            "tick_lateness_p99_s": late_p99,
            "neighbour_age_p50_s": age_p50,
            "neighbour_age_p99_s": age_p99,
            "cpu_cores": cpu,
            "agent_cpu_per_vehicle": worker_cpu / n,
            "vehicle_cpu_per_vehicle": vehicle_cpu / n,
            "recorder_missing_samples": recording.missing,
            "samples": int(recording.times.size),
            "sample_interval_max_s": (float(np.max(np.diff(recording.times)))
                                      if recording.times.size > 1 else math.nan),
        }
