"""Plain state shared by a vehicle's parts: its home and the external target.

Frames: local NED (metres, m/s) relative to the vehicle's home, which is also its
LOCAL_POSITION_NED origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from vehicle_sim.vehicle.geodesy import GeodeticToLocal

# Target.kind values
NO_TARGET = "none"
TAKEOFF = "takeoff"
POSITION = "pos"
VELOCITY = "vel"
ACCELERATION = "accel"
POSITION_VELOCITY = "posvel"
YAW_ONLY = "yaw"

MAX_SANE_POS = 1.0e6  # m
MAX_SANE_VEL = 1.0e3  # m/s
MAX_SANE_ACC = 1.0e3  # m/s^2


@dataclass
class Home:
    """A vehicle's home and local origin: WGS-84 ``lat``/``lon`` (deg), ``alt`` AMSL (m)."""

    lat: float
    lon: float
    alt: float
    _to_local: GeodeticToLocal | None = field(default=None, init=False, repr=False,
                                              compare=False)

    def to_ned(self, lat: float, lon: float, alt_amsl: float) -> tuple[float, float, float]:
        """WGS-84 position (deg, m AMSL) as NED metres from this home (the heights as
        pymap3d.geodetic2ned takes them, AMSL for both)."""
        conv = self._to_local
        if conv is None or conv.origin != (self.lat, self.lon, self.alt):
            conv = self._to_local = GeodeticToLocal(self.lat, self.lon, self.alt)
        return conv(lat, lon, alt_amsl)


@dataclass
class Target:
    """An external target (NED m, m/s, m/s^2 relative to home; yaw rad, yaw rate rad/s).

    ``kind`` is one of the module's kind constants (``pos``, ``vel``, ``accel``,
    ``posvel``, ``yaw``, ``takeoff``, ``none``); ``type_mask`` and ``frame`` are the
    SET_POSITION_TARGET fields it came from (echoed in POSITION_TARGET_LOCAL_NED);
    ``stamp`` is when it was set, on the vehicle's simulated clock (s).
    """

    kind: str = NO_TARGET
    pos: list[float] | None = None
    vel: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    acc: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float | None = None
    yaw_rate: float | None = None
    stamp: float = 0.0
    type_mask: int = 0
    frame: int = 1


def wrap_pi(a: float) -> float:
    """Angle ``a`` (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def finite(*xs: float) -> bool:
    """True when every value is finite."""
    return all(math.isfinite(x) for x in xs)
