"""The vectorised printf text of numeric tables (:mod:`swarm_bridge.fixed_text`)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_bridge.fixed_text import fixed_rows, format_rows, printf_rows

DECIMALS: list[int | None] = [3, None, 4, 0, 1, 6, 9]

# near ties of every format, signed zeros, tiny negatives and large values
EDGES = [0.0, -0.0, 0.03125, -0.03125, 0.00005, -0.00001, 0.0005, 0.5, 1.5, 2.5, -2.5,
         9999.99995, 12345.6789, 1e-300, -1e-300, 123456789.0, 2.0**40, 0.125, 0.375,
         99.99999999995, 1e9 + 0.5]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.one_of(st.floats(-1e12, 1e12, allow_nan=False),
                                   st.sampled_from(EDGES)), min_size=7, max_size=7),
                min_size=1, max_size=40),
       st.lists(st.integers(-2**40, 2**40), min_size=40, max_size=40))
def test_format_rows_has_the_bytes_of_printf(values: list[list[float]],
                                             ids: list[int]) -> None:
    table = np.array(values, dtype=float)
    table[:, 1] = ids[:table.shape[0]]
    assert format_rows(table, DECIMALS) == printf_rows(table, DECIMALS)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-6, 7))
def test_fixed_rows_formats_random_tables_exactly(seed: int, magnitude: float) -> None:
    rng = np.random.default_rng(seed)
    table = rng.normal(0.0, 10.0**magnitude, (500, 7))
    table[:, 1] = rng.integers(-1000, 1000, 500)
    text = fixed_rows(table, DECIMALS)
    assert text is None or text == printf_rows(table, DECIMALS)


def test_fixed_rows_leaves_ties_and_non_finite_values_to_printf() -> None:
    for odd in (0.03125, np.nan, np.inf, 2.0**60):  # 0.03125: "%.4f" rounds the tie to even
        table = np.array([[1.0, 2.0, odd, 0.0, 0.0, 0.0, 0.0]])
        assert fixed_rows(table, DECIMALS) is None
        assert format_rows(table, DECIMALS) == printf_rows(table, DECIMALS)
    assert fixed_rows(np.array([[1.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0]]), DECIMALS) is None


def test_fixed_rows_keeps_the_sign_of_values_that_round_to_zero() -> None:
    table = np.array([[-0.0, -0.0, -0.00001, -0.4, -0.04, -1e-7, -1e-10]])
    assert fixed_rows(table, DECIMALS) == b"-0.000,0,-0.0000,-0,-0.0,-0.000000,-0.000000000\n"
