"""The telemetry's NED -> WGS-84 conversion agrees with pymap3d's."""

from __future__ import annotations

import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.vehicle.geodesy import LocalToGeodetic, ecef_to_geodetic

offset = st.floats(-50_000.0, 50_000.0, allow_nan=False)
DEG_TOL = 1e-11  # deg: about a micrometre, far below GLOBAL_POSITION_INT's 1e-7 deg
ALT_TOL = 1e-6  # m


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
