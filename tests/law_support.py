"""The flock law of a loaded configuration, built as the simulator and the agent build it."""

from __future__ import annotations

from swarm_bridge.config import Config
from swarm_bridge.flock.law import FlockLaw


def config_law(config: Config) -> FlockLaw:
    """:meth:`FlockLaw.from_sections` with every section of ``config`` that the law reads."""
    return FlockLaw.from_sections(config.flock, config.swarm.dim, safety=config.safety,
                                  olfati_saber=config.olfati_saber, spaced=config.spaced,
                                  obstacles=config.obstacles,
                                  altitudes=config.altitude_bounds)
