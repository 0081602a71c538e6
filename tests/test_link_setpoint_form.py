"""The setpoint form per autopilot: ArduPilot gets the acceleration, PX4 a reference state."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from swarm_bridge.frames import ENU_TO_NED, SwarmFrame
from swarm_bridge.link import modes
from swarm_bridge.link.setpoint_form import (
    AccelerationForm,
    FeedForwardForm,
    setpoint_form_for,
)

FRAME = SwarmFrame(47.397742, 8.545594, 488.0)


class FakeLink:
    """Records what would be sent."""

    def __init__(self, flavour: str) -> None:
        self.flavour = flavour
        self.sent: list[tuple[str, Any]] = []

    def send_accel_ned(self, accel: np.ndarray) -> None:
        self.sent.append(("accel", np.array(accel)))

    def send_global_target(self, point: tuple[float, float, float], velocity: np.ndarray,
                           accel: np.ndarray) -> None:
        self.sent.append(("global", (point, np.array(velocity), np.array(accel))))


def test_ardupilot_gets_the_acceleration_in_ned() -> None:
    link = FakeLink(modes.ARDUPILOT)
    AccelerationForm().send(link, np.array([1.0, 2.0, 3.0]), np.zeros(3), np.zeros(3), 0.0)
    kind, accel = link.sent[0]
    assert kind == "accel"
    np.testing.assert_allclose(accel, ENU_TO_NED @ np.array([1.0, 2.0, 3.0]))


def test_ardupilot_gets_three_floats_as_an_array() -> None:
    from_array, from_floats = FakeLink(modes.ARDUPILOT), FakeLink(modes.ARDUPILOT)
    for accel in ([1.0, -2.0, 3.0], [0.0, 0.25, -0.5]):
        AccelerationForm().send(from_array, np.array(accel), np.zeros(3), np.zeros(3), 0.0)
        AccelerationForm().send(from_floats, tuple(accel), np.zeros(3), np.zeros(3), 0.0)
        np.testing.assert_array_equal(from_floats.sent[-1][1], ENU_TO_NED @ np.array(accel))
    assert [a.tolist() for _, a in from_array.sent] == [a.tolist() for _, a in from_floats.sent]


def test_px4_reference_integrates_the_command_from_the_measured_state() -> None:
    link = FakeLink(modes.PX4)
    form = FeedForwardForm(FRAME)
    accel = np.array([0.0, 1.0, 0.0])  # 1 m/s^2 north
    start = np.array([5.0, -3.0, 10.0])
    for k in range(21):  # 1 s at 20 Hz, the vehicle at the reference's velocity, held back
        form.send(link, accel, start, accel * k * 0.05, k * 0.05)
    point, velocity, ff = link.sent[-1][1]
    np.testing.assert_allclose(ff, ENU_TO_NED @ accel)
    np.testing.assert_allclose(velocity, [1.0, 0.0, 0.0], atol=1e-9)  # NED: north 1 m/s
    north = FRAME.to_enu(*point) - start
    np.testing.assert_allclose(north, [0.0, 0.5, 0.0], atol=1e-3)  # a t^2 / 2


def test_px4_reference_stays_near_the_measurement() -> None:
    link = FakeLink(modes.PX4)
    form = FeedForwardForm(FRAME, max_offset=3.0, max_lead=2.0)
    for k in range(400):  # 20 s of 1 m/s^2 while the vehicle stays put
        form.send(link, np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), k * 0.05)
    point, velocity, _ = link.sent[-1][1]
    assert np.all(np.abs(velocity) <= 2.0 + 1e-9)
    assert np.all(np.abs(FRAME.to_enu(*point)) <= 3.0 + 1e-3)


def test_px4_reference_velocity_relaxes_towards_the_measured_one() -> None:
    form = FeedForwardForm(FRAME, relax_time=5.0)
    position, velocity = form.reference(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 1.0]),
                                        0.0)
    for k in range(1, 101):  # 5 s at 20 Hz, no command, the vehicle measured at rest there
        position, velocity = form.reference(np.zeros(3), position, np.zeros(3), k * 0.05)
    assert 0.3 < velocity[2] < 0.4  # about exp(-1) of the 1 m/s it started with


def test_px4_reference_velocity_does_not_relax_towards_a_vehicle_catching_up() -> None:
    form = FeedForwardForm(FRAME, relax_time=5.0, relax_offset=0.5)
    form.reference(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    behind = np.array([0.0, 0.0, -2.0])  # 2 m below the reference, climbing at 1.5 m/s
    _, velocity = form.reference(np.zeros(3), behind, np.array([0.0, 0.0, 1.5]), 0.05)
    np.testing.assert_allclose(velocity, np.zeros(3))


def _lone_px4_rise(relax_time: float) -> float:
    """m the vehicle rises over the last 30 s of 60 s after a climb ended at 0.3 m/s up,
    as a lone agent flies it on PX4: the law only damps the measured velocity (k_v =
    sqrt 3), which GLOBAL_POSITION_INT gives in whole cm/s; PX4 flies the reference."""
    form = FeedForwardForm(FRAME, relax_time=relax_time)
    z, vz = 20.0, 0.3
    heights = []
    for k in range(1200):  # 60 s at 20 Hz
        measured = np.array([0.0, 0.0, round(vz * 100.0) / 100.0])
        accel = -np.sqrt(3.0) * measured
        position, velocity = form.reference(accel, np.array([0.0, 0.0, z]), measured,
                                            k * 0.05)
        z, vz = position[2], velocity[2]  # PX4's loops keep the vehicle on the reference
        heights.append(z)
    return heights[-1] - heights[600]


def test_px4_lone_agent_does_not_creep_on_a_velocity_the_telemetry_rounds_away() -> None:
    assert _lone_px4_rise(math.inf) > 0.1  # the unrelaxed reference creeps for good
    assert abs(_lone_px4_rise(5.0)) < 0.01


def test_px4_reference_restarts_after_a_pause() -> None:
    form = FeedForwardForm(FRAME, max_gap=0.5)
    form.reference(np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), 0.0)
    form.reference(np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), 0.1)
    here, moving = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, 0.0])
    position, velocity = form.reference(np.zeros(3), here, moving, 5.0)
    np.testing.assert_allclose(position, here)
    np.testing.assert_allclose(velocity, moving)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0, 0.0]), np.array([0.0, np.inf, 0.0])])
def test_px4_non_finite_input_is_refused(bad: np.ndarray) -> None:
    link = FakeLink(modes.PX4)
    form = FeedForwardForm(FRAME)
    with pytest.raises(ValueError, match="non-finite"):
        form.send(link, bad, np.zeros(3), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        form.send(link, np.zeros(3), np.zeros(3), bad, 0.0)
    assert link.sent == []


def test_the_form_is_chosen_by_flavour() -> None:
    assert isinstance(setpoint_form_for(modes.PX4, FRAME), FeedForwardForm)
    assert isinstance(setpoint_form_for(modes.ARDUPILOT, FRAME), AccelerationForm)
    assert isinstance(setpoint_form_for(modes.UNKNOWN, FRAME), AccelerationForm)


def _px4_climb_peak(form: FeedForwardForm, target: float = 17.0) -> float:
    """Peak altitude (m) of a climb from 0 m to ``target`` as the agent flies it on PX4:
    the law with no neighbours (the identity-weight LQR, k_p = 1, k_v = sqrt 3, limited to
    5 m/s^2) at 20 Hz through ``form``, and a model of PX4 v1.16's OFFBOARD take-off: no
    thrust for COM_SPOOLUP_TIME = 1 s, then the climb limit ramped from -g / MPC_Z_VEL_P_ACC
    to MPC_Z_VEL_MAX_UP = 3 m/s over MPC_TKO_RAMP_T = 3 s without the acceleration
    feed-forward, a velocity loop of MPC_Z_VEL_P_ACC = 4 1/s on the setpoint PX4 makes of
    the reference (its position P gain of 1 1/s)."""
    link = FakeLink(modes.PX4)
    z = vz = peak = 0.0
    dt, tick = 0.005, 10  # vehicle step (s) and agent tick (steps)
    for k in range(int(25.0 / dt)):
        t = k * dt
        if k % tick == 0:
            u = float(np.clip(-(z - target) - np.sqrt(3.0) * vz, -5.0, 5.0))
            form.send(link, np.array([0.0, 0.0, u]), np.array([0.0, 0.0, z]),
                      np.array([0.0, 0.0, vz]), t)
            point, velocity, ff = link.sent[-1][1]
            ref_z, ref_vz, ff_up = FRAME.to_enu(*point)[2], -velocity[2], -ff[2]
        if t < 1.0:
            continue
        ramp = min(1.0, (t - 1.0) / 3.0)
        limit = -9.81 / 4.0 + ramp * (3.0 + 9.81 / 4.0)
        vz_sp = min(ref_vz + (ref_z - z), limit)
        vz += (4.0 * (vz_sp - vz) + (ff_up if ramp >= 1.0 else 0.0)) * dt
        z += vz * dt
        if z < 0.0:  # on the ground
            z, vz = 0.0, max(vz, 0.0)
        peak = max(peak, z)
    return peak


def test_px4_climb_does_not_overshoot_a_reference_the_vehicle_could_not_follow() -> None:
    peak = _px4_climb_peak(FeedForwardForm(FRAME))
    assert 17.0 <= peak < 17.5, peak
