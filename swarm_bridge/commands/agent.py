"""``swarm-bridge agent``: one flock agent next to one autopilot (a companion computer).

    swarm-bridge agent --config FILE --mavlink CONN [--sysid ID] [--swarm ID]
                       [--signing-key FILE]
                       [--zenoh-connect EP ...] [--zenoh-listen EP ...] [--zenoh-config FILE]

``CONN`` is a pymavlink connection string (``udpout:127.0.0.1:14561``,
``udpin:0.0.0.0:14550``, ``tcp:host:5760``, ``/dev/ttyACM0,921600``). The agent opens its
own Zenoh session, takes control of the vehicle, waits for the swarm command ``start``
(or starts at once with ``agent.start = "immediately"``) and flocks. SIGINT/SIGTERM stop
it: the vehicle is left holding (or landing, ``agent.exit_action = "land"``) and the logs
are flushed. A status line is logged every ``--status`` seconds.

``--signing-key FILE`` (``mavlink.signing_key``) signs every MAVLink message the agent
sends and drops every unsigned, forged or replayed one it receives (counted in the link's
``signature_rejected``); the vehicle needs the same key (``swarm-bridge keys provision``).
The last signing timestamp is kept in ``FILE.timestamp``, so a restart never goes back.

Exit codes: 0 after a clean stop, 1 if the agent could not take control (or failed, or
the vehicle rebooted with ``agent.on_reboot = "leave"``),
2 for a configuration error, 3 if the MAVLink connection or Zenoh could not be opened.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import run_agents, shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.commands.common import StopSignal, add_swarm_options, swarm_overrides
from swarm_bridge.config import load_config
from swarm_bridge.link import ConnectError
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.cells import cell_grid
from swarm_bridge.share.session import ZenohOpenError, open_session

log = logging.getLogger("swarm_bridge.agent")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("agent", help="fly one vehicle as a member of the flock",
                            description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mavlink", required=True, metavar="CONN",
                        help="pymavlink connection string to the autopilot")
    parser.add_argument("--sysid", type=int, default=None, metavar="ID",
                        help="the vehicle's MAVLink sysid (agent.sysid; default: the first "
                             "autopilot heard)")
    parser.add_argument("--signing-key", metavar="FILE", default=None,
                        help="MAVLink 2 signing key file, 64 hex characters "
                             "(mavlink.signing_key)")
    parser.add_argument("--status", type=float, default=2.0, metavar="S",
                        help="seconds between status lines (default 2; 0 for none)")
    parser.add_argument("--log-level", default="INFO",
                        choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    add_swarm_options(parser)
    parser.set_defaults(func=run)


def _setup_logging(level: str) -> None:
    root = logging.getLogger()
    if not root.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(
            "%(asctime)s %(levelname)-7s %(name)s: %(message)s", "%H:%M:%S"))
        root.addHandler(handler)
    root.setLevel(level)


def run(args: argparse.Namespace) -> int:
    """Run one agent until a signal, or until it is done or has failed."""
    _setup_logging(args.log_level)
    overrides = swarm_overrides(args)
    overrides["agent.sysid"] = args.sysid
    overrides["mavlink.signing_key"] = args.signing_key
    config = load_config(args.config, overrides)
    try:
        session = open_session(config.zenoh)
    except ZenohOpenError as exc:
        log.error("%s", exc)
        return 3
    try:
        bus = SwarmBus(session, config.swarm.id, prefix=config.zenoh.prefix,
                       cells=cell_grid(config.share, config.flock.b))
        try:
            try:
                agent = Agent.connect(config, args.mavlink, bus)
            except ConnectError as exc:
                log.error("%s", exc)
                return 3
            return _fly(agent, args.status)
        finally:
            bus.close()
    finally:
        session.close()
        logging.shutdown()


def _fly(agent: Agent, status_every: float) -> int:
    stop = threading.Event()
    status_stop = threading.Event()

    def status() -> None:
        while not status_stop.wait(status_every):
            log.info("%s", agent.status())

    reporter = threading.Thread(target=status, name="agent-status", daemon=True)
    with StopSignal() as signals:
        watcher = threading.Thread(target=lambda: (signals.wait(None), stop.set()),
                                   name="agent-signals", daemon=True)
        watcher.start()
        if status_every > 0:
            reporter.start()
        try:
            run_agents([agent], stop)
        finally:
            status_stop.set()
            if signals.stopped:
                log.info("signal %s: shutting down", signals.signum)
            shutdown_agents([agent])
    log.info("%s", agent.status())
    if agent.phase is AgentPhase.FAILED:
        log.error("agent failed: %s", agent.failure)
        return 1
    if agent.phase is AgentPhase.REBOOTED:
        log.error("agent stopped: %s", agent.failure)
        return 1
    return 0
