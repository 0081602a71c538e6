"""``sitl.vehicle_params`` checked against the simulated vehicle before anything is launched.

The config loader checks the NAME=VALUE form; which NAMEs exist is vehicle_sim's own
knowledge, and swarm_bridge never imports vehicle_sim. So the run asks ``vehicle-sim
--list-params FLAVOUR`` (the same executable it is about to launch) and refuses an unknown
NAME as a configuration error naming the file and key, instead of a vehicle-sim child that
dies at boot.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterable, Sequence

from swarm_bridge.errors import ConfigError

LIST_TIMEOUT = 60.0
"""s for ``vehicle-sim --list-params`` to answer (an interpreter start on a loaded machine)."""


def vehicle_param_names(flavour: str) -> set[str]:
    """The parameter names ``vehicle-sim --param`` accepts for ``flavour`` (upper case).

    Raises
    ------
    RuntimeError
        If vehicle-sim cannot be asked (it exits non-zero or does not answer in time).
    """
    argv = [sys.executable, "-m", "vehicle_sim", "--list-params", flavour]
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=LIST_TIMEOUT,
                              check=False)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"vehicle-sim --list-params {flavour}: no answer in "
                           f"{LIST_TIMEOUT:g} s") from None
    if done.returncode != 0:
        raise RuntimeError(f"vehicle-sim --list-params {flavour} failed: {done.stderr.strip()}")
    return {line.split()[0] for line in done.stdout.splitlines() if line.strip()}


def check_vehicle_params(params: Sequence[str], flavours: Iterable[str], source: str) -> None:
    """Refuse any ``NAME=VALUE`` of ``params`` whose NAME a vehicle of ``flavours`` lacks.

    ``source`` is where the list came from (the config file, or ``command line``).

    Raises
    ------
    ConfigError
        Key ``sitl.vehicle_params``, naming the flavour and the item.
    """
    if not params:
        return
    for flavour in flavours:
        known = vehicle_param_names(flavour)
        for item in params:
            if item.partition("=")[0].strip().upper() not in known:
                raise ConfigError(source, "sitl.vehicle_params",
                                  f"NAME=VALUE with NAME a parameter of the {flavour} vehicle "
                                  f"(vehicle-sim --list-params {flavour})", item)
