"""The one default site of a simulated swarm, shared by both halves of the project.

``vehicle-sim --home`` defaults to it and ``swarm.origin`` defaults to it, so a simulator
and an agent started without either setting agree on where the swarm is. It lives in its
own leaf package because neither half may import the other (the agent never imports
``vehicle_sim``; the simulator never imports ``swarm_bridge``); this package imports
nothing.

The site is ArduPilot SITL's default location, CMAC (Canberra Model Aircraft Club,
``Tools/autotest/locations.txt``), so the simulator's vehicles start where ArduCopter
SITL's do.
"""

from __future__ import annotations

DEFAULT_ORIGIN: tuple[float, float, float] = (-35.363261, 149.165230, 584.0)
"""deg, deg, m: latitude, longitude and WGS-84 altitude of the default swarm origin."""

__all__ = ["DEFAULT_ORIGIN"]
