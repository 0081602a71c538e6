"""The setpoint form per autopilot: ArduPilot gets the acceleration, PX4 a reference state."""

from __future__ import annotations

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


def test_px4_reference_integrates_the_command_from_the_measured_state() -> None:
    link = FakeLink(modes.PX4)
    form = FeedForwardForm(FRAME)
    accel = np.array([0.0, 1.0, 0.0])  # 1 m/s^2 north
    start = np.array([5.0, -3.0, 10.0])
    for k in range(21):  # 1 s at 20 Hz, the vehicle not moving at all
        form.send(link, accel, start, np.zeros(3), k * 0.05)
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
