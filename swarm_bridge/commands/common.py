"""Options shared by every command that joins a swarm: ``sitl``, ``agent``, ``monitor``,
``command`` (DESIGN section 6).

``--swarm ID`` and the Zenoh transport options (the same set as zenoh-python's examples)
map onto the config's ``swarm`` and ``[zenoh]`` sections as dotted overrides, so a flag
is validated exactly like a file value and wins over it::

    add_swarm_options(parser)                    # in register()
    config = load_config(args.config, swarm_overrides(args))
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path
from typing import Any


def add_swarm_options(parser: argparse.ArgumentParser, *, config: bool = True) -> None:
    """Add ``--swarm``, ``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-config`` and,
    with ``config=True``, an optional ``--config FILE``.

    Pass ``config=False`` for a command that already has its own ``--config`` (``sitl``,
    through ``add_run_options``).
    """
    group = parser.add_argument_group("swarm and Zenoh")
    if config:
        group.add_argument("--config", type=Path, default=None,
                           help="TOML configuration file (default: built-in defaults)")
    group.add_argument("--swarm", metavar="ID", default=None,
                       help="swarm id, the key segment of swarm/<ID>/... (swarm.id; "
                            "default from the config, else 'default')")
    group.add_argument("--zenoh-connect", metavar="EP", action="append", default=None,
                       help="Zenoh endpoint to connect to, e.g. tcp/192.168.1.10:7447; "
                            "repeatable (zenoh.connect)")
    group.add_argument("--zenoh-listen", metavar="EP", action="append", default=None,
                       help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447; "
                            "repeatable (zenoh.listen)")
    group.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help="Zenoh json5 config file used as the base (zenoh.config)")


def swarm_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """Dotted config overrides from the swarm options (``None`` where not given).

    For example ``{"swarm.id": "alpha", "zenoh.connect": ["tcp/10.0.0.1:7447"],
    "zenoh.listen": None, "zenoh.config": None}``; ``load_config`` ignores the ``None``s.
    """
    return {
        "swarm.id": args.swarm,
        "zenoh.connect": args.zenoh_connect,
        "zenoh.listen": args.zenoh_listen,
        "zenoh.config": args.zenoh_config,
    }


class StopSignal:
    """Turn SIGINT and SIGTERM into a flag for the duration of a ``with`` block.

    A long-running command (``monitor``, ``router``) polls :meth:`wait` and then closes
    its Zenoh objects in order, instead of dying in a KeyboardInterrupt half-way through.
    The previous handlers are restored on exit. Main thread only.
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        self._previous: dict[int, Any] = {}
        self.signum: int | None = None

    def _handle(self, signum: int, _frame: object) -> None:
        self.signum = signum
        self._event.set()

    def __enter__(self) -> StopSignal:
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *_exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    @property
    def stopped(self) -> bool:
        """Whether a signal has arrived."""
        return self._event.is_set()

    def wait(self, timeout: float | None) -> bool:
        """Sleep up to ``timeout`` s (``None``: forever); True once a signal has arrived."""
        if timeout is not None:
            return self._event.wait(timeout)
        while not self._event.wait(0.2):  # short waits: the handler runs between them
            pass
        return True
