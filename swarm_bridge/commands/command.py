"""``swarm-bridge command start|hold|land|goto X,Y``: send one swarm command.

Publishes a :class:`~swarm_bridge.share.command.SwarmCommand` on
``PREFIX/<swarm>/command``. Delivery: Zenoh drops a publication that no subscriber matches
yet, and a fresh session needs a moment to learn the routes, so the command first waits
(``--wait``, default 3 s) until at least one subscriber matches the key; it then publishes
the same payload ``--repeat`` times (default 3, ``--interval`` apart; receivers
de-duplicate identical payloads, so a late or lossy subscriber still gets one), and
lingers 0.2 s before closing so the last message leaves the socket. Exit code 0 when a
subscriber matched, 1 when none did within ``--wait`` (the command was sent anyway).
"""

from __future__ import annotations

import argparse
import sys
import time

from swarm_bridge.commands.common import add_swarm_options, swarm_overrides
from swarm_bridge.config import load_config
from swarm_bridge.share.command import KINDS, SwarmCommand, encode_command, parse_target
from swarm_bridge.share.keys import command_key
from swarm_bridge.share.session import ZenohOpenError, open_session

LINGER = 0.2
"""s between the last publication and closing the session."""


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("command", help="send a swarm command: start, hold, land, goto X,Y",
                            description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("kind", choices=KINDS, help="the command")
    parser.add_argument("target", nargs="?", default=None, metavar="X,Y",
                        help="goto destination, ENU metres in the swarm frame (e.g. 40,40)")
    add_swarm_options(parser)
    parser.add_argument("--wait", type=float, default=3.0, metavar="S",
                        help="seconds to wait for a matching subscriber (default 3)")
    parser.add_argument("--repeat", type=int, default=3, metavar="N",
                        help="publish the same command N times (default 3)")
    parser.add_argument("--interval", type=float, default=0.1, metavar="S",
                        help="seconds between repeats (default 0.1)")
    parser.set_defaults(func=run, _parser=parser)


def _matching(publisher: object) -> bool:
    status = publisher.matching_status  # type: ignore[attr-defined]
    return bool(getattr(status, "matching", status))


def run(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args._parser
    target = None
    if args.kind == "goto":
        if args.target is None:
            parser.error("goto needs a target X,Y (ENU metres), e.g. goto 40,40")
        try:
            target = parse_target(args.target)
        except ValueError as exc:
            parser.error(str(exc))
    elif args.target is not None:
        parser.error(f"{args.kind} takes no target (got {args.target!r})")
    if args.repeat < 1 or not 0.0 <= args.interval <= 10.0 or not 0.0 <= args.wait <= 3600.0:
        parser.error("--repeat must be >= 1, --interval 0..10 s, --wait 0..3600 s")
    config = load_config(args.config, swarm_overrides(args))
    key = command_key(config.zenoh.prefix, config.swarm.id)
    try:
        session = open_session(config.zenoh)
    except ZenohOpenError as exc:
        print(f"swarm-bridge command: {exc}", file=sys.stderr)
        return 1
    with session:
        publisher = session.declare_publisher(key)
        start = time.monotonic()
        while not _matching(publisher) and time.monotonic() - start < args.wait:
            time.sleep(0.01)
        matched = _matching(publisher)
        waited = time.monotonic() - start
        cmd = SwarmCommand(kind=args.kind, target=target, seq=int(time.time() * 1000) & 0xFFFFFFFF,
                           time=time.time())
        payload = encode_command(cmd)
        for i in range(args.repeat):
            if i:
                time.sleep(args.interval)
            publisher.put(payload)
        time.sleep(LINGER)
        publisher.undeclare()
    what = cmd.kind if target is None else f"goto {target[0]:g},{target[1]:g}"
    if not matched:
        print(f"swarm-bridge command: no subscriber on {key} within {args.wait:g} s; "
              f"{what} sent anyway (seq {cmd.seq}), probably to no one", file=sys.stderr)
        return 1
    print(f"sent {what} (seq {cmd.seq}) on {key}, {args.repeat}x; "
          f"subscribers matched after {waited:.2f} s")
    return 0
