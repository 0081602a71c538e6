"""Options shared by the commands that run a scenario: ``sim``, ``sitl`` and ``bench``.

``--n``, ``--seed``, ``--duration``, ``--strategy`` and ``--filter`` override the config
(the flag wins); ``--initial`` replaces the drawn initial states.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from swarm_bridge.config import Config
from swarm_bridge.errors import ConfigError
from swarm_bridge.scenario import draw_initial, read_initial_csv


def on_off(value: str) -> bool:
    """Parse ``on``/``off`` for ``--filter``."""
    if value not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected on or off, got {value!r}")
    return value == "on"


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Add the scenario options of DESIGN section 6."""
    parser.add_argument("--config", required=True, type=Path, help="TOML configuration file")
    parser.add_argument("--n", type=int, help="number of vehicles (swarm.n)")
    parser.add_argument("--seed", type=int, help="scenario seed (swarm.seed)")
    parser.add_argument("--duration", type=float, help="run length in seconds (sim.duration)")
    parser.add_argument("--strategy", help="reference strategy (flock.strategy)")
    parser.add_argument("--filter", type=on_off, metavar="on|off",
                        help="safety filter (safety.enabled)")
    parser.add_argument("--initial", type=Path,
                        help="initial states CSV (sysid,x,y,vx,vy or sysid,x,y,z,vx,vy,vz)")
    parser.add_argument("--out", required=True, type=Path, help="output directory")


def run_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """Dotted config overrides from the scenario flags (``None`` where not given)."""
    return {
        "swarm.n": args.n,
        "swarm.seed": args.seed,
        "sim.duration": args.duration,
        "flock.strategy": args.strategy,
        "safety.enabled": args.filter,
    }


def initial_states(config: Config, initial: Path | None,
                   sysid_base: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Sysids (N,) and initial states (N, 2f): from ``--initial`` or drawn with the seed
    (numbered from ``sysid_base``, see :func:`~swarm_bridge.scenario.draw_initial`).

    With ``--initial``, the CSV's agent count must match ``swarm.n`` when ``--n`` was given
    explicitly; the caller passes the config loaded with the CSV's count otherwise.
    """
    if initial is None:
        return draw_initial(config, sysid_base=sysid_base)
    sysids, states = read_initial_csv(initial, config.swarm.dim)
    if sysids.size != config.swarm.n:
        raise ConfigError("command line", "--initial",
                          f"{config.swarm.n} agents (swarm.n)", f"{sysids.size} in {initial}")
    bounds = config.altitude_bounds
    if bounds is not None:
        outside = [int(s) for s, z in zip(sysids, states[:, 2], strict=True)
                   if not bounds[0] <= z <= bounds[1]]
        if outside:
            raise ConfigError("command line", "--initial",
                              f"initial altitudes z between swarm.min_altitude = {bounds[0]:g} m"
                              f" and swarm.max_altitude = {bounds[1]:g} m",
                              f"sysids {outside} outside in {initial}")
    return sysids, states
