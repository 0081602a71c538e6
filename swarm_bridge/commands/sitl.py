"""``swarm-bridge sitl``: a whole simulated swarm on this machine, over real MAVLink and Zenoh.

With ``--join EP`` it is one part of a swarm spread over several machines: no router of
its own (its workers and recorder connect to the Zenoh router at EP), vehicles numbered
from ``--sysid-base K``, and the flight begins with the swarm's ``start`` (sent by
``swarm-bridge command start``, or by any other sender on the swarm's command key)
instead of one it sends itself.

The Zenoh options of every swarm command apply (``--swarm``, ``--zenoh-config``,
``--zenoh-listen``, ``--zenoh-connect``): without ``--join`` they shape the run's embedded
router (its base file, the endpoints it also listens on for ``monitor`` and ``command``,
the routers it links to); with ``--join``, ``--zenoh-config`` is the base of its client
sessions (see :mod:`swarm_bridge.sitl.zenoh_sessions`).

``--rerun`` (a spawned viewer), ``--rerun-connect ADDR`` (a running one) and
``--rerun-save FILE.rrd`` stream the flight to Rerun as it is recorded: the agents,
their velocities, the neighbour links, the obstacles and the flock metrics
(:mod:`swarm_bridge.rerun_live`).
"""

from __future__ import annotations

import argparse
import signal
import sys
from types import FrameType

from rich.console import Console

from swarm_bridge.commands.common import add_swarm_options, swarm_overrides
from swarm_bridge.commands.run_options import add_run_options, initial_states, run_overrides
from swarm_bridge.commands.sim import load_run_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.report import print_summary
from swarm_bridge.rerun_live import RerunError, add_rerun_options, rerun_target
from swarm_bridge.scenario import ScenarioError
from swarm_bridge.sitl.processes import ChildFailedError
from swarm_bridge.sitl.run import SitlRun


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("sitl", help="fly a simulated swarm: vehicles, router, agents",
                            description=__doc__)
    add_run_options(parser)
    parser.add_argument("--vehicles", choices=("sim", "arducopter", "px4"),
                        help="vehicle-sim, or one real firmware process per vehicle "
                             "(sitl.vehicles)")
    parser.add_argument("--firmware", metavar="PATH",
                        help="the arducopter / px4 executable (sitl.firmware; default "
                             "$SWARM_BRIDGE_ARDUCOPTER / $SWARM_BRIDGE_PX4, else shared/)")
    parser.add_argument("--flavour", choices=("ardupilot", "px4", "mixed"),
                        help="vehicle-sim's flavour (sitl.flavour)")
    parser.add_argument("--workers", type=int, help="agent worker processes (sitl.workers)")
    parser.add_argument("--join", metavar="EP",
                        help="join the swarm at this Zenoh router, e.g. tcp/10.0.0.1:7447: no "
                             "router of its own, wait for the swarm's start (sitl.join)")
    parser.add_argument("--sysid-base", type=int, metavar="K",
                        help="number the vehicles K, K+1, ... (sitl.sysid_base; default 1); "
                             "with --initial, the CSV's first sysid")
    parser.add_argument("--no-live", action="store_true", help="no live terminal view")
    parser.add_argument("--secure", action="store_true",
                        help="keys in OUT/keys, signed MAVLink, mutual-TLS Zenoh with access "
                             "control")
    add_swarm_options(parser, config=False)
    add_rerun_options(parser)
    parser.set_defaults(func=run)


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    config = load_run_config(args, {"sitl.flavour": args.flavour, "sitl.workers": args.workers,
                                    "sitl.join": args.join, "sitl.sysid_base": args.sysid_base,
                                    "sitl.vehicles": args.vehicles,
                                    "sitl.firmware": args.firmware, **swarm_overrides(args)})
    try:
        rerun = rerun_target(args)
    except RerunError as exc:
        raise ConfigError("command line", "--rerun-connect", "HOST:PORT or "
                          "rerun+http://HOST:PORT/proxy", args.rerun_connect) from exc
    if args.secure and config.sitl.join:
        raise ConfigError("command line", "--secure", "a run with its own router (the keys of "
                          "a joined swarm come from its router's keys init), not with --join",
                          config.sitl.join)
    try:
        sysids, initial = initial_states(config, args.initial, config.sitl.sysid_base)
    except ScenarioError as exc:
        raise ConfigError("command line", "--initial", "a valid initial-state CSV",
                          str(exc)) from None
    if args.initial is not None and args.sysid_base is not None and sysids[0] != args.sysid_base:
        raise ConfigError("command line", "--sysid-base", f"the first sysid of {args.initial}",
                          args.sysid_base)
    overrides = {**run_overrides(args), **swarm_overrides(args), "swarm.n": config.swarm.n,
                 "sitl.flavour": config.sitl.flavour, "sitl.workers": config.sitl.workers,
                 "sitl.vehicles": config.sitl.vehicles, "sitl.firmware": config.sitl.firmware}
    # Explicit, also for SIGINT: a process started in the background by a shell inherits
    # SIGINT ignored, and Python then never raises KeyboardInterrupt for it.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _terminate)
    run = SitlRun(config, args.config, overrides, sysids, initial, args.out,
                  seed=None if args.initial else config.swarm.seed,
                  live=not args.no_live and sys.stderr.isatty(), secure=args.secure,
                  rerun=rerun)
    try:
        result = run.run()
    except (ChildFailedError, TimeoutError, RuntimeError, OSError) as exc:
        print(f"swarm-bridge sitl: {exc}", file=sys.stderr)
        return 1
    cap = result.capacity
    console = Console()
    print_summary(result.metrics, config.flock.d, "sitl", args.out, console)
    on_time = cap["on_time_fraction"]
    age50, age99 = cap["neighbour_age_p50_s"], cap["neighbour_age_p99_s"]
    console.print(
        f"control ticks on time: {'n/a' if on_time is None else f'{100 * on_time:.1f} %'}"
        f" ({cap['late_ticks']} late, {cap['missed_ticks']} missed, of {cap['ticks']});"
        f" neighbour age p50/p99: "
        f"{'n/a' if age50 is None else f'{1000 * age50:.0f}/{1000 * age99:.0f} ms'}; "
        f"CPU per vehicle: agents {100 * cap['agent_cpu_per_vehicle']:.1f} %, "
        f"vehicles {100 * cap['vehicle_cpu_per_vehicle']:.1f} % of a core")
    if cap["brakes"]:
        causes = ", ".join(f"{count} {cause}" for cause, count in sorted(cap["brakes"].items()))
        console.print(f"brakes: {causes} ({cap['brake_setpoints']} zero-velocity setpoints)")
    return 0
