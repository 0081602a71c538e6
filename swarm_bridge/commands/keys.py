"""``swarm-bridge keys init DIR --swarm ID --agents 1-10 --operators 1 --router tls/HOST:PORT``:
make the keys of a secure swarm (:mod:`swarm_bridge.keys.init` lists the files).

Then run, each with its own file::

    swarm-bridge router --zenoh-config DIR/router.json5
    swarm-bridge agent  --zenoh-config DIR/agent-3.json5 --signing-key DIR/mavlink-3.key ...
    swarm-bridge monitor --zenoh-config DIR/operator-1.json5
    swarm-bridge command start --zenoh-config DIR/operator-1.json5

``swarm-bridge keys provision --mavlink CONN --key DIR/mavlink-3.key [--current-key FILE]``
gives vehicle 3 its key (SETUP_SIGNING) and checks that it then signs with it.

Copy to each machine only its own files and ``ca.pem``; ``ca.key`` signs new identities
and stays with whoever runs the swarm.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mavsign


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("keys", help="make the certificates, Zenoh configs and MAVLink "
                                         "keys of a secure swarm",
                            description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    keys_sub = parser.add_subparsers(dest="keys_command", required=True, metavar="ACTION")
    init = keys_sub.add_parser("init", help="write a CA, certificates, Zenoh configs with "
                                            "access control and MAVLink keys to DIR")
    init.add_argument("directory", type=Path, metavar="DIR", help="output directory")
    init.add_argument("--swarm", metavar="ID", required=True, help="the swarm id")
    init.add_argument("--agents", metavar="IDS", required=True,
                      help="agent sysids, e.g. 1-10 or 1,3,5")
    init.add_argument("--operators", metavar="N", type=int, default=1,
                      help="operator identities operator-1..N (default 1)")
    init.add_argument("--router", metavar="EP", required=True,
                      help="where the router listens, tls/HOST:PORT")
    init.add_argument("--name", metavar="HOST", action="append", default=[],
                      help="another DNS name or IP address of the router (a SAN entry), "
                           "repeatable; the first is what clients connect to when --router "
                           "listens on 0.0.0.0")
    init.add_argument("--prefix", default="swarm", help="key prefix (zenoh.prefix)")
    init.set_defaults(func=run_init, _parser=init)
    prov = keys_sub.add_parser("provision", help="give a vehicle its signing key with "
                                                 "SETUP_SIGNING and check it signs with it")
    prov.add_argument("--mavlink", required=True, metavar="CONN",
                      help="pymavlink connection string to the autopilot")
    prov.add_argument("--key", required=True, metavar="FILE",
                      help="the new key file (64 hex characters), e.g. DIR/mavlink-3.key")
    prov.add_argument("--current-key", metavar="FILE", default=None,
                      help="the key the vehicle signs with now, if it signs already")
    prov.add_argument("--sysid", type=int, default=None, metavar="ID",
                      help="the vehicle's sysid (default: the first autopilot heard)")
    prov.add_argument("--timeout", type=float, default=10.0, metavar="S",
                      help="seconds to wait for each heartbeat (default 10)")
    prov.set_defaults(func=run_provision)


def run_provision(args: argparse.Namespace) -> int:
    from swarm_bridge.keys.provision import ProvisionError, provision  # pymavlink: on use

    try:
        key = mavsign.read_key(args.key)
        current = mavsign.read_key(args.current_key) if args.current_key else None
    except mavsign.KeyFileError as exc:
        print(f"swarm-bridge keys provision: {exc}", file=sys.stderr)
        return 2
    try:
        sysid = provision(args.mavlink, key, current=current, sysid=args.sysid,
                          timeout=args.timeout)
    except ProvisionError as exc:
        print(f"swarm-bridge keys provision: {exc}", file=sys.stderr)
        return 1
    print(f"vehicle {sysid} on {args.mavlink} now signs with {args.key}")
    return 0


def run_init(args: argparse.Namespace) -> int:
    from swarm_bridge.keys.init import init_keys, parse_id_range, parse_tls_endpoint

    parser: argparse.ArgumentParser = args._parser
    try:
        router = parse_tls_endpoint(args.router)
        agents = parse_id_range(args.agents)
    except ValueError as exc:
        parser.error(str(exc))
    if not 0 <= args.operators <= 1000:
        parser.error(f"--operators must be 0..1000, got {args.operators}")
    try:
        keyset = init_keys(args.directory, swarm=args.swarm, agents=agents,
                           operators=args.operators, router=router, names=tuple(args.name),
                           prefix=args.prefix)
    except (ValueError, FileExistsError, OSError) as exc:
        print(f"swarm-bridge keys init: {exc}", file=sys.stderr)
        return 1
    print(f"wrote keys for swarm {args.swarm} to {keyset.directory}: router.json5, "
          f"{len(keyset.agents)} agents ({', '.join(f'agent-{s}' for s in keyset.agents)}), "
          f"{len(keyset.operators)} operators, {len(keyset.mavlink)} MAVLink keys")
    return 0
