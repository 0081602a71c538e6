"""The ``swarm-bridge`` command line: one sub-command per module in ``swarm_bridge.commands``.

Each command module exposes ``register(subparsers)``, which adds its parser and sets
``func`` (a callable taking the parsed arguments and returning an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from swarm_bridge import __version__
from swarm_bridge.errors import ConfigError

COMMANDS = ("sim", "sitl", "bench", "monitor", "command", "router", "agent", "keys")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="swarm-bridge",
        description="LQR flocking over MAVLink and Zenoh: simulate, fly SITL, fly real vehicles.",
    )
    parser.add_argument("--version", action="version", version=f"swarm-bridge {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"swarm_bridge.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarm-bridge`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"swarm-bridge {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
