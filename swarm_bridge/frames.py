"""Frames and units at the MAVLink edge (DESIGN section 2).

- The swarm frame is ENU metres (x east, y north, z up) around ``swarm.origin``
  (latitude, longitude in degrees, altitude in metres). Agents place themselves in it
  from GLOBAL_POSITION_INT, never from LOCAL_POSITION_NED, whose origin is each
  autopilot's own EKF origin.
- MAVLink local frames are NED (x north, y east, z down). A vector goes from one to the
  other by the rotation :data:`ENU_TO_NED` (no origin needed); it is its own inverse.
- MAVLink's scaled integers (degE7, mm, cm/s) become SI only here, in
  :func:`global_position_values` (and :func:`global_position_from_msg`).

The altitude datum is the one the autopilot reports in GLOBAL_POSITION_INT.alt (AMSL on
ArduPilot and PX4); ``swarm.origin``'s altitude must be given in the same datum, so the
swarm frame's up axis is consistent between vehicles.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
import pymap3d

ENU_TO_NED: np.ndarray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Rotation taking an ENU vector (east, north, up) to NED (north, east, down)."""
ENU_TO_NED.setflags(write=False)

NED_TO_ENU: np.ndarray = ENU_TO_NED.T.copy()
"""Rotation taking an NED vector to ENU (the transpose of :data:`ENU_TO_NED`, equal to it)."""
NED_TO_ENU.setflags(write=False)


def enu_to_ned(vector: np.ndarray) -> np.ndarray:
    """An ENU vector (3,) (any unit) expressed in NED."""
    return ENU_TO_NED @ np.asarray(vector, dtype=float)


def ned_to_enu(vector: np.ndarray) -> np.ndarray:
    """An NED vector (3,) (any unit) expressed in ENU."""
    return NED_TO_ENU @ np.asarray(vector, dtype=float)


EARTH_RADIUS = 6_371_008.8
"""m: the mean Earth radius (IUGG), for great-circle distances."""
WGS84_A = 6_378_137.0
"""m: the WGS-84 semi-major axis (pymap3d's default ellipsoid)."""
WGS84_B = 6_356_752.31424518
"""m: the WGS-84 semi-minor axis."""


def geodetic_to_ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """WGS-84 geodetic point (deg, deg, m above the ellipsoid) to ECEF (m), in scalar
    ``math``: pymap3d's ``geodetic2ecef`` formula without its array handling (an agent
    converts one fix per tick)."""
    phi, lam = math.radians(lat), math.radians(lon)
    sin_phi, cos_phi = math.sin(phi), math.cos(phi)
    a2, b2 = WGS84_A * WGS84_A, WGS84_B * WGS84_B
    radius = a2 / math.sqrt(a2 * cos_phi * cos_phi + b2 * sin_phi * sin_phi)
    return ((radius + alt) * cos_phi * math.cos(lam), (radius + alt) * cos_phi * math.sin(lam),
            (radius * (b2 / a2) + alt) * sin_phi)


@dataclass(frozen=True)
class SwarmFrame:
    """The swarm ENU frame around a geodetic origin (degrees, degrees, metres)."""

    lat0: float
    lon0: float
    alt0: float

    @classmethod
    def from_origin(cls, origin: tuple[float, float, float]) -> SwarmFrame:
        """The frame of ``swarm.origin`` = (latitude deg, longitude deg, altitude m)."""
        lat, lon, alt = (float(v) for v in origin)
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
            raise ValueError(f"origin {origin!r} is not a valid (lat, lon, alt)")
        return cls(lat, lon, alt)

    @functools.cached_property
    def _enu_basis(self) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """The origin in ECEF (m) and sin/cos of its latitude and longitude."""
        phi, lam = math.radians(self.lat0), math.radians(self.lon0)
        return (geodetic_to_ecef(self.lat0, self.lon0, self.alt0),
                (math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)))

    def to_enu(self, lat: float, lon: float, alt: float) -> np.ndarray:
        """Geodetic point (deg, deg, m) to swarm ENU position (3,) in metres (pymap3d's
        ``geodetic2enu``, WGS-84, in scalar arithmetic)."""
        (x0, y0, z0), (sin_phi, cos_phi, sin_lam, cos_lam) = self._enu_basis
        x, y, z = geodetic_to_ecef(lat, lon, alt)
        dx, dy, dz = x - x0, y - y0, z - z0
        t = cos_lam * dx + sin_lam * dy
        return np.array([-sin_lam * dx + cos_lam * dy, -sin_phi * t + cos_phi * dz,
                         cos_phi * t + sin_phi * dz])

    def ground_distance(self, lat: float, lon: float) -> float:
        """Great-circle distance (m, on a sphere of the mean Earth radius) from the origin to
        the geodetic point (deg, deg); altitude does not count."""
        p0, p1 = math.radians(self.lat0), math.radians(lat)
        a = (math.sin((p1 - p0) / 2.0) ** 2 + math.cos(p0) * math.cos(p1)
             * math.sin(math.radians(lon - self.lon0) / 2.0) ** 2)
        return 2.0 * EARTH_RADIUS * math.asin(min(1.0, math.sqrt(a)))

    def to_geodetic(self, enu: np.ndarray) -> tuple[float, float, float]:
        """Swarm ENU position (3,) in metres to a geodetic point (deg, deg, m)."""
        e, n, u = (float(v) for v in np.asarray(enu, dtype=float).reshape(3))
        lat, lon, alt = pymap3d.enu2geodetic(e, n, u, self.lat0, self.lon0, self.alt0, deg=True)
        return float(lat), float(lon), float(alt)


class GlobalFix(msgspec.Struct, frozen=True):
    """GLOBAL_POSITION_INT in SI units.

    ``lat``/``lon`` in degrees, ``alt`` AMSL in metres, ``relative_alt`` above home in
    metres, ``velocity_ned`` (3,) in m/s (NED; a link's fix carries the estimate of
    :mod:`swarm_bridge.link.velocity`, the rate of the position, rather than the message's
    vx, vy, vz), ``time_boot`` in seconds since the autopilot booted. (A frozen struct: a
    link builds one per fix, in a tenth of a frozen dataclass's time.)
    """

    lat: float
    lon: float
    alt: float
    relative_alt: float
    velocity_ned: np.ndarray
    time_boot: float


GlobalValues = tuple[float, float, float, float, float, float, float, float]
"""GLOBAL_POSITION_INT in SI: lat deg, lon deg, alt m AMSL, relative_alt m, vx, vy, vz m/s
NED, time_boot s."""


def global_position_values(msg: Any) -> GlobalValues | None:
    """GLOBAL_POSITION_INT ``msg`` in SI (:data:`GlobalValues`), or ``None`` when it holds
    no fix.

    degE7 -> degrees, mm -> m, cm/s -> m/s. A message at exactly (0, 0) (what autopilots
    send before a GPS fix) or outside the valid latitude/longitude range gives ``None``.
    """
    try:
        lat = msg.lat * 1e-7
        lon = msg.lon * 1e-7
        alt = msg.alt * 1e-3
        rel = msg.relative_alt * 1e-3
        vx, vy, vz = float(msg.vx) * 1e-2, float(msg.vy) * 1e-2, float(msg.vz) * 1e-2
        boot = msg.time_boot_ms * 1e-3
    except (AttributeError, TypeError, ValueError):
        return None
    if msg.lat == 0 and msg.lon == 0:
        return None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    if not (math.isfinite(alt) and math.isfinite(rel) and math.isfinite(vx)
            and math.isfinite(vy) and math.isfinite(vz)):
        return None
    return lat, lon, alt, rel, vx, vy, vz, boot


def global_position_from_msg(msg: Any) -> GlobalFix | None:
    """Convert a GLOBAL_POSITION_INT message to SI (:func:`global_position_values`), or
    ``None`` when it holds no fix."""
    values = global_position_values(msg)
    if values is None:
        return None
    lat, lon, alt, rel, vx, vy, vz, boot = values
    return GlobalFix(lat, lon, alt, rel, np.array((vx, vy, vz)), boot)
