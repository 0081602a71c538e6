"""``swarm-bridge bench KIND ...``: benchmarks, never part of the test run.

Each benchmark is a module ``swarm_bridge.bench.<kind>`` with ``register(subparsers)``.
"""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS: tuple[str, ...] = ("conformance", "fleet", "firmware", "flock", "law", "share", "sitl",
                               "soak",
                               "tick")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("bench", help="run a benchmark (flock, sitl, ...)")
    kinds = parser.add_subparsers(dest="bench", required=True, metavar="KIND")
    for name in BENCHMARKS:
        importlib.import_module(f"swarm_bridge.bench.{name}").register(kinds)
