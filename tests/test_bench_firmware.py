"""``bench firmware``'s comparison: RMS between phase trajectories, parameters per flavour."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from swarm_bridge.bench.firmware import _params_of, compare, trajectory_rms
from vehicle_sim.cli import name_value


def _trace(times: np.ndarray, north: np.ndarray, v_north: np.ndarray) -> list[list[float]]:
    zero = np.zeros_like(times)
    return np.column_stack([times, zero, north, zero, zero, v_north, zero]).tolist()


def test_identical_trajectories_have_zero_rms_and_an_offset_shows() -> None:
    t = np.linspace(0.0, 2.0, 41)
    a = _trace(t, 0.5 * t ** 2, t)
    assert trajectory_rms(a, a) == {"position_m": 0.0, "velocity_ms": 0.0}
    # the other run sampled at other times, 1 m further north throughout, same velocity
    t2 = np.linspace(0.0, 2.5, 17)
    b = _trace(t2, 0.5 * t2 ** 2 + 1.0, t2)
    rms = trajectory_rms(a, b)
    assert rms is not None
    assert rms["position_m"] == pytest.approx(1.0, abs=0.02)
    assert rms["velocity_ms"] == pytest.approx(0.0, abs=0.01)


def test_compare_rates_the_common_phases_and_their_mean() -> None:
    t = np.linspace(0.0, 1.0, 11)
    fw = {"traces": {"takeoff": _trace(t, t, t), "land": _trace(t, t, t)}}
    sim = {"traces": {"takeoff": _trace(t, t + 2.0, t)}}
    out = compare(fw, sim)
    assert set(out) == {"takeoff", "mean"}
    assert out["mean"]["position_m"] == pytest.approx(2.0)
    assert trajectory_rms(_trace(t[:1], t[:1], t[:1]), _trace(t, t, t)) is None


def test_vehicle_params_go_to_the_flavours_that_have_them() -> None:
    params = dict([name_value("sim_drag=0.25"), name_value("MPC_XY_P=1")])
    assert _params_of("ardupilot", params) == {"SIM_DRAG": 0.25}
    assert _params_of("px4", params) == {"SIM_DRAG": 0.25, "MPC_XY_P": 1.0}
    for bad in ("SIM_DRAG", "SIM_DRAG=nan", "=1"):
        with pytest.raises(argparse.ArgumentTypeError):
            name_value(bad)
