"""Local NED <-> WGS-84 for one fixed origin, in plain floats (the telemetry and setpoint
hot paths), and NED -> WGS-84 for arrays of origins (a fleet's telemetry at once).

:class:`LocalToGeodetic` is ``pymap3d.ned2geodetic`` and :class:`GeodeticToLocal`
``pymap3d.geodetic2ned`` with the origin's ECEF position and rotation computed once: the
same WGS-84 formulas (NED <-> ECEF by the origin's rotation, geodetic -> ECEF by the prime
vertical radius, ECEF -> geodetic by You (2000), the closed form pymap3d uses), without
pymap3d's per-call numpy arrays, which cost tens of microseconds a call at 50 Hz per
vehicle. :class:`LocalToGeodeticArrays` is :class:`LocalToGeodetic` of one point per
origin, as numpy operations on the arrays of all of them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pymap3d

_WGS84 = pymap3d.Ellipsoid.from_name("wgs84")
A = _WGS84.semimajor_axis  # m
B = _WGS84.semiminor_axis  # m
_E = math.sqrt(A * A - B * B)  # linear eccentricity, m
_E2 = _E * _E
_B2_A2 = (B / A) ** 2
_TINY = 1e-8  # m: numpy.isclose(x, 0)'s tolerance, as pymap3d tests it


def geodetic_to_ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """ECEF ``x``, ``y``, ``z`` (m) of WGS-84 ``lat``, ``lon`` (deg), ``alt`` (m above the
    ellipsoid), as ``pymap3d.geodetic2ecef`` computes them."""
    phi, lam = math.radians(lat), math.radians(lon)
    sp, cp = math.sin(phi), math.cos(phi)
    n = A * A / math.hypot(A * cp, B * sp)  # the prime vertical's radius of curvature
    return ((n + alt) * cp * math.cos(lam), (n + alt) * cp * math.sin(lam),
            (n * _B2_A2 + alt) * sp)


def _ned_to_ecef(r: tuple[Any, Any, Any, Any], x0: Any, y0: Any, z0: Any,
                 n: Any, e: Any, d: Any) -> tuple[Any, Any, Any]:
    """ECEF (m) of the point ``n``, ``e``, ``d`` (NED m) from an origin at ECEF ``x0``,
    ``y0``, ``z0`` whose latitude and longitude give ``r`` = (sin lat, cos lat, sin lon,
    cos lon); floats or numpy arrays (one origin per element) alike."""
    sp, cp, sl, cl = r
    up = -d
    t = cp * up - sp * n
    return x0 + cl * t - sl * e, y0 + sl * t + cl * e, z0 + sp * up + cp * n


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
        return ecef_to_geodetic(*_ned_to_ecef(self._r, self._x0, self._y0, self._z0, n, e, d))


class GeodeticToLocal:
    """WGS-84 (lat deg, lon deg, alt m above the ellipsoid) to NED metres from the origin
    ``origin`` = (``lat0``, ``lon0`` deg, ``alt0`` m above the ellipsoid)."""

    __slots__ = ("_r", "_x0", "_y0", "_z0", "origin")

    def __init__(self, lat0: float, lon0: float, alt0: float) -> None:
        self.origin = (lat0, lon0, alt0)
        self._x0, self._y0, self._z0 = geodetic_to_ecef(lat0, lon0, alt0)
        phi, lam = math.radians(lat0), math.radians(lon0)
        self._r = (math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam))

    def __call__(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """(north, east, down) m of the point ``lat``, ``lon`` (deg), ``alt`` (m)."""
        sp, cp, sl, cl = self._r
        x, y, z = geodetic_to_ecef(lat, lon, alt)
        u, v, w = x - self._x0, y - self._y0, z - self._z0
        t = cl * u + sl * v
        east = -sl * u + cl * v
        up = cp * t + sp * w
        north = -sp * t + cp * w
        return north, east, -up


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


class LocalToGeodeticArrays:
    """:class:`LocalToGeodetic` of many origins at once: ``lat0``, ``lon0`` (deg), ``alt0``
    (m above the ellipsoid) are arrays, one origin per element; a call converts one NED
    point per origin. Equal to the scalar conversion to rounding (numpy's transcendental
    functions may differ from ``math``'s in the last bit)."""

    def __init__(self, lat0: np.ndarray, lon0: np.ndarray, alt0: np.ndarray) -> None:
        origins = [LocalToGeodetic(float(a), float(b), float(c))
                   for a, b, c in zip(lat0, lon0, alt0, strict=True)]
        self._x0 = np.array([o._x0 for o in origins])
        self._y0 = np.array([o._y0 for o in origins])
        self._z0 = np.array([o._z0 for o in origins])
        r = np.array([o._r for o in origins]).reshape(-1, 4).T
        self._r = (r[0], r[1], r[2], r[3])

    def __call__(self, n: np.ndarray, e: np.ndarray, d: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat deg, lon deg, alt m) arrays of the points ``n``, ``e``, ``d`` (NED m)."""
        return ecef_to_geodetic_arrays(*_ned_to_ecef(self._r, self._x0, self._y0, self._z0,
                                                     n, e, d))


def ecef_to_geodetic_arrays(x: np.ndarray, y: np.ndarray, z: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ecef_to_geodetic` elementwise (ECEF m -> lat deg, lon deg, alt m)."""
    with np.errstate(all="ignore"):
        rxy2 = x * x + y * y
        q = rxy2 + z * z - _E2
        u = np.sqrt(0.5 * q + 0.5 * np.hypot(q, 2.0 * _E * z))
        hxy = np.hypot(x, y)
        hue = np.hypot(u, _E)
        beta = np.arctan(hue / u * z / hxy)
        cb = np.cos(beta)
        beta += (B * u - A * hue + _E2) * np.sin(beta) / (A * hue / cb - _E2 * cb)
        axis = (np.abs(u) <= _TINY) | (np.abs(hxy) <= _TINY)
        if axis.any():  # at the centre or on the polar axis
            beta = np.where(axis, np.where(np.abs(z) <= _TINY, 0.0,
                                           np.copysign(math.pi / 2, z)), beta)
        lat = np.arctan(A / B * np.tan(beta))
        lon = np.arctan2(y, x)
        alt = np.hypot(z - B * np.sin(beta), hxy - A * np.cos(beta))
        alt = np.where(rxy2 / (A * A) + z * z / (B * B) < 1.0, -alt, alt)
    return np.degrees(lat), np.degrees(lon), alt
