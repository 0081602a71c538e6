"""The in-place held step of the numerical simulator against :func:`numsim.hold_step`."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.numsim import HeldStep, hold_step


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 30), st.sampled_from([2, 3]),
       st.sampled_from([0.001, 0.01, 0.02]), st.integers(1, 12))
def test_held_step_is_hold_step_bit_for_bit(seed: int, n: int, dim: int, dt: float,
                                            steps: int) -> None:
    rng = np.random.default_rng(seed)
    states = rng.normal(0.0, 50.0, (n, 2 * dim))
    reference = states.copy()
    held = HeldStep(states, dim, dt)
    for tick in range(3):
        command = rng.normal(0.0, 3.0, (n, dim))
        if tick:
            held.hold(command)
        else:
            command = np.zeros((n, dim))  # before the first hold: no command
        for _ in range(steps):
            held.step()
            reference = hold_step(reference, command, dt)
            np.testing.assert_array_equal(states, reference)
