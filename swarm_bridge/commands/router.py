"""``swarm-bridge router --listen EP``: a Zenoh router, for a field network without zenohd.

Runs a Zenoh session in router mode on the ``--listen`` endpoints (default
``tcp/0.0.0.0:7447``), optionally linked to other routers with ``--connect``; agents,
``monitor`` and ``command`` connect to it with ``--zenoh-connect tcp/<router>:7447``.
With ``--zenoh-config FILE`` and no ``--listen``, the file's
``listen/endpoints`` are used (``swarm-bridge keys init`` writes a ``router.json5`` with a
``tls/`` endpoint, mTLS and access control). Prints one ready line, then runs until SIGINT or
SIGTERM. Multicast scouting stays off unless the config turns it on; peers learn each
other through the router (gossip).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from swarm_bridge.commands.common import StopSignal
from swarm_bridge.config import ZenohConfig, load_config
from swarm_bridge.share.session import ZenohOpenError, open_session, zenoh_config

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("router", help="run a Zenoh router (where no zenohd runs)",
                            description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", metavar="EP", action="append", default=None,
                        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN})")
    parser.add_argument("--connect", metavar="EP", action="append", default=None,
                        help="another router to link to, repeatable")
    parser.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="Zenoh json5 config file used as the base (zenoh.config)")
    parser.add_argument("--config", type=Path, default=None,
                        help="TOML configuration file ([zenoh] section)")
    parser.set_defaults(func=run)


def _file_listen(zcfg: ZenohConfig) -> list[str]:
    """The listen endpoints of the router's json5 file (``[]`` if it cannot be read)."""
    try:
        endpoints = json.loads(zenoh_config(zcfg).get_json("listen/endpoints"))
    except ZenohOpenError:
        return []
    if isinstance(endpoints, dict):
        endpoints = endpoints.get("router", [])
    return [str(ep) for ep in endpoints]


def run(args: argparse.Namespace) -> int:
    overrides = {"zenoh.mode": "router", "zenoh.listen": args.listen,
                 "zenoh.connect": args.connect, "zenoh.config": args.zenoh_config}
    config = load_config(args.config, overrides)
    zcfg = config.zenoh
    if not zcfg.listen and not zcfg.config:
        config = load_config(args.config, {**overrides, "zenoh.listen": [DEFAULT_LISTEN]})
        zcfg = config.zenoh
    listening = zcfg.listen or _file_listen(zcfg)
    with StopSignal() as stop:
        try:
            session = open_session(zcfg)
        except ZenohOpenError as exc:
            print(f"swarm-bridge router: {exc}", file=sys.stderr)
            return 1
        with session:
            print(f"swarm-bridge router: ready, zid {session.zid()}, listening on "
                  f"{', '.join(listening)}"
                  + (f", linked to {', '.join(zcfg.connect)}" if zcfg.connect else ""),
                  flush=True)
            stop.wait(None)
        print("swarm-bridge router: stopped", flush=True)
    return 0
