"""The run's own sections: ``[swarm]`` (who flies and where the frame is), ``[scenario]``
(how initial states are drawn) and ``[sim]`` (the numerical simulator and run length).

Frames: positions in the swarm frame are ENU metres around ``swarm.origin``. The rules
``sim.sample_rate <= 1 / sim.dt``, ``scenario.square``'s order and the altitude bounds
(min < max, the take-off and initial altitudes of a 3-D flock inside them) are checked by
the loader.
"""

from __future__ import annotations

from typing import Annotated

from sitl_origin import DEFAULT_ORIGIN
from swarm_bridge.section import FLOAT_MAX, Finite, Section, check, non_negative, one_of, positive

ORIGIN = "[lat in -90..90, lon in -180..180, finite alt]"


class SwarmConfig(Section):
    """Who is in the swarm and where its frame is."""

    # swarm name, the Zenoh key segment
    id: Annotated[str, check("a non-empty name without / * $ ? #", pattern=r"^[^/*$?#]+$")] \
        = "default"
    n: Annotated[int, check("an integer >= 1", ge=1)] = 10  # number of vehicles
    seed: Annotated[int, check("an integer >= 0", ge=0)] = 0  # random seed of the scenario
    dim: Annotated[int, check("2 or 3", ge=2, le=3)] = 2  # flock dimension f: 2 (planar) or 3
    # m: flight altitude above the origin (planar flocks; a 3-D flock's destination
    # altitude for goto), above the ground
    altitude: Annotated[float, positive("an altitude > 0 m")] = 10.0
    # m above the origin (ENU up): a 3-D flock's safety filter keeps every vehicle
    # between these (barrier constraints); min < max, the take-off altitudes inside
    min_altitude: Annotated[float, positive("an altitude > 0 m")] = 2.0
    max_altitude: Annotated[float, positive("an altitude > 0 m")] = 120.0
    # deg, deg, m: swarm frame origin: latitude, longitude, WGS-84 altitude (default
    # vehicle-sim's default home, ArduPilot SITL's CMAC)
    origin: tuple[Annotated[float, check(ORIGIN, ge=-90.0, le=90.0)],
                  Annotated[float, check(ORIGIN, ge=-180.0, le=180.0)],
                  Annotated[float, check(ORIGIN, ge=-FLOAT_MAX, le=FLOAT_MAX)]] \
        = DEFAULT_ORIGIN


class ScenarioConfig(Section):
    """How initial states are drawn when no ``--initial`` CSV is given."""

    square: tuple[Finite, Finite] = (-60.0, 60.0)  # m: initial positions uniform in [lo, hi]^f
    # m: a 3-D flock's initial altitudes (ENU up) uniform in [lo, hi] instead of the
    # square; default [swarm.min_altitude, swarm.max_altitude]
    altitudes: tuple[Finite, Finite] | None = None
    # m: smallest distance between two drawn initial positions
    min_spacing: Annotated[float, non_negative("a distance >= 0")] = 0.0


class SimConfig(Section):
    """The numerical simulator and the run length shared by ``sim`` and ``sitl``."""

    # s: integration step (the exact step under the held command, or the RK4 step)
    dt: Annotated[float, check("a step 0 < dt <= 0.01 s", gt=0.0, le=0.01)] = 0.01
    duration: Annotated[float, positive("a duration > 0 s")] = 60.0  # s: length of a run
    sample_rate: Finite = 20.0  # Hz: trajectory samples, 10 Hz .. 1 / dt
    # hold: the command computed at each agent tick (agent.rate) and held until the next,
    # as the live agent does; rk4: the continuous law, evaluated at every RK4 stage
    integration: one_of("hold", "rk4") = "hold"
