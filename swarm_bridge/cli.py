"""The ``swarm-bridge`` command line: one sub-command per module in ``swarm_bridge.commands``.

Each command module exposes ``register(subparsers)``, which adds its parser and sets
``func`` (a callable taking the parsed arguments and returning an exit code).

Only the module of the command being run is imported: a command's module loads what
that command needs (matplotlib, Zenoh, vehicle_sim, ...), so importing
all of them would make every command, ``--help`` included, pay for every other. The
others appear in the top-level parser with their summary line (:data:`COMMANDS`) alone.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from swarm_bridge import __version__
from swarm_bridge.errors import ConfigError

COMMANDS: dict[str, str] = {
    "sim": "simulate the flocking math alone (no network)",
    "sitl": "fly a simulated swarm: vehicles, router, agents",
    "bench": "run a benchmark (flock, sitl, ...)",
    "monitor": "live member table of a swarm (or --json lines)",
    "command": "send a swarm command: start, hold, land, goto X,Y",
    "router": "run a Zenoh router (where no zenohd runs)",
    "agent": "fly one vehicle as a member of the flock",
    "keys": "make the certificates, Zenoh configs and MAVLink keys of a secure swarm",
}
"""Every command and its summary line (the same as its module's parser help)."""


def chosen_command(argv: Sequence[str]) -> str | None:
    """The command named on the command line (the first argument that is not an
    option), or ``None`` when there is none or it is unknown."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser: the full parser of ``command`` (its module imported), every
    other command by its summary line alone."""
    parser = argparse.ArgumentParser(
        prog="swarm-bridge",
        description="LQR flocking over MAVLink and Zenoh: simulate, fly SITL, fly real vehicles.",
    )
    parser.add_argument("--version", action="version", version=f"swarm-bridge {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, summary in COMMANDS.items():
        if name == command:
            importlib.import_module(f"swarm_bridge.commands.{name}").register(sub)
        else:
            sub.add_parser(name, help=summary)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarm-bridge`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(chosen_command(argv))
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
