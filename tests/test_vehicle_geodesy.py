"""The telemetry's NED -> WGS-84 conversion and the setpoints' WGS-84 -> NED agree with
pymap3d's; the conversion of arrays of origins with the scalar one."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.vehicle.geodesy import (
    GeodeticToLocal,
    LocalToGeodetic,
    LocalToGeodeticArrays,
    ecef_to_geodetic,
    ecef_to_geodetic_arrays,
)
from vehicle_sim.vehicle.state import Home

offset = st.floats(-50_000.0, 50_000.0, allow_nan=False)
DEG_TOL = 1e-11  # deg: about a micrometre, far below GLOBAL_POSITION_INT's 1e-7 deg
ALT_TOL = 1e-6  # m
NED_TOL = 1e-6  # m


@settings(deadline=None, max_examples=300)
@given(lat0=st.floats(-89.9, 89.9), lon0=st.floats(-180.0, 180.0),
       alt0=st.floats(-500.0, 9000.0), n=offset, e=offset, d=offset)
def test_matches_pymap3d(lat0, lon0, alt0, n, e, d):
    lat, lon, alt = LocalToGeodetic(lat0, lon0, alt0)(n, e, d)
    ref = pymap3d.ned2geodetic(n, e, d, lat0, lon0, alt0)
    assert lat == pytest.approx(float(ref[0]), abs=DEG_TOL)
    lon_diff = (lon - float(ref[1]) + 180.0) % 360.0 - 180.0
    assert lon_diff == pytest.approx(0.0, abs=DEG_TOL)
    assert alt == pytest.approx(float(ref[2]), abs=ALT_TOL)


def test_origin_maps_to_itself():
    assert LocalToGeodetic(-35.363261, 149.165230, 584.0)(0.0, 0.0, 0.0) == pytest.approx(
        (-35.363261, 149.165230, 584.0), abs=1e-9)


@pytest.mark.parametrize("z, lat", [(6_356_752.314245179, 90.0), (-6_356_752.314245179, -90.0)])
def test_poles(z, lat):
    got = ecef_to_geodetic(0.0, 0.0, z)
    assert got[0] == pytest.approx(lat)
    assert got[2] == pytest.approx(0.0, abs=1e-6)


@settings(deadline=None, max_examples=300)
@given(lat0=st.floats(-89.9, 89.9), lon0=st.floats(-180.0, 180.0),
       alt0=st.floats(-500.0, 9000.0), n=offset, e=offset, d=offset)
def test_geodetic_to_local_matches_pymap3d(lat0, lon0, alt0, n, e, d):
    lat, lon, alt = (float(c) for c in pymap3d.ned2geodetic(n, e, d, lat0, lon0, alt0))
    ref = pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, alt0)
    got = GeodeticToLocal(lat0, lon0, alt0)(lat, lon, alt)
    assert got == pytest.approx([float(c) for c in ref], abs=NED_TOL)
    assert got == pytest.approx((n, e, d), abs=1e-5)


def test_home_follows_a_moved_origin():
    home = Home(-35.363261, 149.165230, 584.0)
    assert home.to_ned(home.lat, home.lon, home.alt) == pytest.approx((0.0, 0.0, 0.0),
                                                                      abs=1e-9)
    home.alt += 10.0
    assert home.to_ned(home.lat, home.lon, 584.0) == pytest.approx((0.0, 0.0, 10.0),
                                                                   abs=1e-6)


@settings(deadline=None, max_examples=100)
@given(points=st.lists(st.tuples(st.floats(-89.9, 89.9), st.floats(-180.0, 180.0),
                                 st.floats(-500.0, 9000.0), offset, offset, offset),
                       min_size=1, max_size=20))
def test_arrays_of_origins_as_the_scalar_conversion(points):
    lat0, lon0, alt0, n, e, d = (np.array(c) for c in zip(*points, strict=True))
    lat, lon, alt = LocalToGeodeticArrays(lat0, lon0, alt0)(n, e, d)
    for k, p in enumerate(points):
        ref = LocalToGeodetic(*p[:3])(*p[3:])
        assert lat[k] == pytest.approx(ref[0], abs=1e-12)
        assert (lon[k] - ref[1] + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-12)
        assert alt[k] == pytest.approx(ref[2], abs=1e-8)


def test_arrays_at_the_poles_and_the_centre():
    z = np.array([6_356_752.314245179, -6_356_752.314245179, 0.0])
    lat, _, _ = ecef_to_geodetic_arrays(np.zeros(3), np.zeros(3), z)
    assert lat == pytest.approx([90.0, -90.0, 0.0])
