"""Frames: swarm ENU <-> geodetic, the ENU/NED rotation, GLOBAL_POSITION_INT to SI."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_bridge.frames import (
    ENU_TO_NED,
    NED_TO_ENU,
    SwarmFrame,
    enu_to_ned,
    global_position_from_msg,
    ned_to_enu,
)

ORIGIN = (48.8566, 2.3522, 35.0)


def test_enu_ned_rotation_is_a_proper_involution() -> None:
    assert np.allclose(ENU_TO_NED @ NED_TO_ENU, np.eye(3))
    assert np.allclose(ENU_TO_NED, ENU_TO_NED.T)
    # a swap of two axes and a flip of the third: determinant +1 (a rotation)
    assert np.linalg.det(ENU_TO_NED) == pytest.approx(1.0)
    east_up = np.array([1.0, 0.0, 2.0])  # 1 m/s^2 east, 2 m/s^2 up
    assert enu_to_ned(east_up) == pytest.approx([0.0, 1.0, -2.0])
    north = np.array([1.0, 0.0, 0.0])  # NED north
    assert ned_to_enu(north) == pytest.approx([0.0, 1.0, 0.0])
    assert not ENU_TO_NED.flags.writeable


def test_origin_maps_to_zero_and_round_trips() -> None:
    frame = SwarmFrame.from_origin(ORIGIN)
    assert frame.to_enu(*ORIGIN) == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    rng = np.random.default_rng(3)
    for enu in rng.uniform(-2000.0, 2000.0, size=(50, 3)):
        lat, lon, alt = frame.to_geodetic(enu)
        assert frame.to_enu(lat, lon, alt) == pytest.approx(enu, abs=1e-6)


@given(lat=st.floats(-89.0, 89.0), lon=st.floats(-180.0, 180.0), alt=st.floats(-500.0, 9000.0),
       north=st.floats(-0.2, 0.2), east=st.floats(-0.2, 0.2), up=st.floats(-500.0, 500.0))
def test_to_enu_is_pymap3ds_geodetic2enu(lat: float, lon: float, alt: float, north: float,
                                          east: float, up: float) -> None:
    frame = SwarmFrame.from_origin((lat, lon, alt))
    point = (lat + north, lon + east, alt + up)
    want = pymap3d.geodetic2enu(*point, lat, lon, alt, deg=True)
    assert frame.to_enu(*point) == pytest.approx(want, abs=1e-6)


def test_known_point_north_and_east() -> None:
    frame = SwarmFrame.from_origin(ORIGIN)
    # one arc-second of latitude is ~30.9 m at 48.9 deg (WGS-84 meridian radius)
    north = frame.to_enu(ORIGIN[0] + 1.0 / 3600.0, ORIGIN[1], ORIGIN[2])
    assert north[0] == pytest.approx(0.0, abs=1e-6)
    assert north[1] == pytest.approx(30.90, abs=0.05)
    assert north[2] == pytest.approx(0.0, abs=1e-3)
    # one arc-second of longitude is ~20.36 m at this latitude
    east = frame.to_enu(ORIGIN[0], ORIGIN[1] + 1.0 / 3600.0, ORIGIN[2] + 10.0)
    assert east[0] == pytest.approx(20.36, abs=0.05)
    assert east[2] == pytest.approx(10.0, abs=1e-3)


def test_invalid_origin_is_refused() -> None:
    with pytest.raises(ValueError, match="origin"):
        SwarmFrame.from_origin((95.0, 0.0, 0.0))


def _gpi(**kw: float) -> SimpleNamespace:
    base = dict(time_boot_ms=12345, lat=488566000, lon=23522000, alt=45000,
                relative_alt=10000, vx=150, vy=-250, vz=-50, hdg=0)
    base.update(kw)
    return SimpleNamespace(**base)


def test_global_position_int_scaled_to_si() -> None:
    fix = global_position_from_msg(_gpi())
    assert fix is not None
    assert fix.lat == pytest.approx(48.8566)
    assert fix.lon == pytest.approx(2.3522)
    assert fix.alt == pytest.approx(45.0)
    assert fix.relative_alt == pytest.approx(10.0)
    assert fix.velocity_ned == pytest.approx([1.5, -2.5, -0.5])
    assert fix.time_boot == pytest.approx(12.345)
    frame = SwarmFrame.from_origin(ORIGIN)
    enu = frame.to_enu(fix.lat, fix.lon, fix.alt)
    assert enu == pytest.approx([0.0, 0.0, 10.0], abs=1e-3)
    assert ned_to_enu(fix.velocity_ned) == pytest.approx([-2.5, 1.5, 0.5])


@pytest.mark.parametrize("bad", [dict(lat=0, lon=0), dict(lat=950000000),
                                 dict(lon=-1900000000)])
def test_global_position_without_fix_is_none(bad: dict[str, int]) -> None:
    assert global_position_from_msg(_gpi(**bad)) is None


def test_global_position_garbage_is_none() -> None:
    assert global_position_from_msg(SimpleNamespace(lat=1)) is None
    assert global_position_from_msg(_gpi(alt=math.nan)) is None
