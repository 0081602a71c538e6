"""Local NED to WGS-84 for one fixed origin, in plain floats (the telemetry hot path).

:class:`LocalToGeodetic` is ``pymap3d.ned2geodetic`` with the origin's ECEF position and
rotation computed once: the same WGS-84 formulas (NED -> ECEF by the origin's rotation,
then ECEF -> geodetic by You (2000), the closed form pymap3d uses), without pymap3d's
per-call numpy arrays, which cost tens of microseconds a call at 50 Hz per vehicle.
"""

from __future__ import annotations

import math

import pymap3d

_WGS84 = pymap3d.Ellipsoid.from_name("wgs84")
A = _WGS84.semimajor_axis  # m
B = _WGS84.semiminor_axis  # m
_E = math.sqrt(A * A - B * B)  # linear eccentricity, m
_E2 = _E * _E
_TINY = 1e-8  # m: numpy.isclose(x, 0)'s tolerance, as pymap3d tests it


class LocalToGeodetic:
    """NED metres from the origin (``lat0``, ``lon0`` deg, ``alt0`` m above the ellipsoid)
    to WGS-84 (lat deg, lon deg, alt m above the ellipsoid)."""

    __slots__ = ("_r", "_x0", "_y0", "_z0")

    def __init__(self, lat0: float, lon0: float, alt0: float) -> None:
        x0, y0, z0 = pymap3d.geodetic2ecef(lat0, lon0, alt0)
        self._x0, self._y0, self._z0 = float(x0), float(y0), float(z0)
        phi, lam = math.radians(lat0), math.radians(lon0)
        sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
        self._r = (sp, cp, sl, cl)

    def __call__(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m) of the point ``n``, ``e``, ``d`` (NED m)."""
        sp, cp, sl, cl = self._r
        up = -d
        t = cp * up - sp * n
        x = self._x0 + cl * t - sl * e
        y = self._y0 + sl * t + cl * e
        z = self._z0 + sp * up + cp * n
        return ecef_to_geodetic(x, y, z)


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """WGS-84 (lat deg, lon deg, alt m) of ECEF ``x``, ``y``, ``z`` (m): You (2000),
    eqns. 4a-4c, 7 and 13, as ``pymap3d.ecef2geodetic`` computes them."""
    r2 = x * x + y * y + z * z
    q = r2 - _E2
    u = math.sqrt(0.5 * q + 0.5 * math.hypot(q, 2.0 * _E * z))
    hxy = math.hypot(x, y)
    hue = math.hypot(u, _E)
    if abs(u) <= _TINY or abs(hxy) <= _TINY:  # at the centre or on the polar axis
        beta = 0.0 if abs(z) <= _TINY else math.copysign(math.pi / 2, z)
    else:
        beta = math.atan(hue / u * z / hxy)
        beta += ((B * u - A * hue + _E2) * math.sin(beta)
                 / (A * hue / math.cos(beta) - _E2 * math.cos(beta)))
    lat = math.atan(A / B * math.tan(beta))
    lon = math.atan2(y, x)
    alt = math.hypot(z - B * math.sin(beta), hxy - A * math.cos(beta))
    if (x * x + y * y) / (A * A) + z * z / (B * B) < 1.0:
        alt = -alt
    return math.degrees(lat), math.degrees(lon), alt
