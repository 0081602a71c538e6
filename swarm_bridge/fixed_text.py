"""printf-style text of numeric tables, vectorised: the bytes of ``"%.Nf"`` and ``"%d"``.

:func:`format_rows` gives, for a float table (R, C), the same ASCII bytes as
``("%.{d0}f,%.{d1}f,...\\n" * R) % tuple(table.ravel())`` (``%d`` where ``decimals`` is
``None``) without formatting a Python float per value: each value is scaled to an integer
count of its last decimal, its digits taken by integer arithmetic on whole columns, and
the row laid out in a fixed-width byte array whose padding is squeezed out at the end.

Exactness. ``%.Nf`` rounds the exact binary value ``z = |x| 10^N`` to the nearest integer
(a tie to even). The scaled value ``y = fl(|x| 10^N)`` (one rounding: 10^N is exact) is
within half an ulp of z, at most ``2^-53 y``. A value whose y lies more than ``2^-50 y``
(:data:`TIE_MARGIN` y) from every half-integer (that distance, ``|y - floor(y) - 1/2|``,
is computed exactly) has z on the same side of it, so ``rint(y)`` is exactly the integer
printf prints (below :data:`LIMIT`, where rint and the int64 digits are exact). A table
with any other value (near a tie, too large, not finite, or a ``%d`` value that is not
an integer) is formatted by ``%`` itself (:func:`format_rows`).
"""

from __future__ import annotations

import numpy as np

TIE_MARGIN = 2.0**-50
"""Scaled values y nearer than this times y to a half-integer are left to ``%`` (module
doc: 8 times the largest rounding error of the scaling)."""
LIMIT = 2.0**50
"""Scaled values at or beyond this magnitude are left to ``%`` (module doc)."""
PAD = 0
"""The byte of the fixed-width layout that is squeezed out."""


def printf_format(decimals: list[int | None]) -> str:
    """The ``%`` row format of the columns: ``%.Nf`` per N, ``%d`` per ``None``, comma
    separated, with a newline."""
    return ",".join("%d" if n is None else f"%.{n}f" for n in decimals) + "\n"


def printf_rows(table: np.ndarray, decimals: list[int | None]) -> bytes:
    """The rows of ``table`` (R, C) formatted by ``%`` with :func:`printf_format` (the
    reference that :func:`fixed_rows` reproduces)."""
    text = printf_format(decimals) * table.shape[0] % tuple(table.ravel().tolist())
    return text.encode("ascii")


def fixed_rows(table: np.ndarray, decimals: list[int | None]) -> bytes | None:
    """The bytes of :func:`printf_rows`, computed on whole columns; ``None`` where a
    value of the table is one this path does not format (module doc)."""
    rows, columns = table.shape
    if columns != len(decimals):
        raise ValueError(f"{columns} columns but {len(decimals)} formats")
    fields = []
    for column, places in enumerate(decimals):
        x = table[:, column]
        if places is None:
            if not (np.all(np.abs(x) < LIMIT) and np.all(np.trunc(x) == x)):
                return None  # also for NaN
            scaled = np.abs(x)
            negative = x < 0.0  # "%d" of -0.0 is "0"
        else:
            scaled = np.abs(x) * 10.0**places
            if not np.all(scaled < LIMIT):  # also for NaN
                return None
            if not np.all(np.abs(scaled - np.floor(scaled) - 0.5) > TIE_MARGIN * scaled):
                return None
            negative = np.signbit(x)  # "%.Nf" keeps the sign of -0.0 and of -0.00001
        fields.append(_Field(np.rint(scaled).astype(np.int64), negative, places or 0))
    layout = np.empty((rows, sum(field.width + 1 for field in fields)), dtype=np.uint8)
    at = 0
    for field in fields:
        field.write(layout[:, at:at + field.width])
        at += field.width
        layout[:, at] = ord(",")
        at += 1
    layout[:, -1] = ord("\n")
    flat = layout.reshape(-1)
    return flat[flat != PAD].tobytes()


def format_rows(table: np.ndarray, decimals: list[int | None]) -> bytes:
    """The bytes of :func:`printf_rows`: :func:`fixed_rows` where it formats every value,
    ``%`` otherwise."""
    text = fixed_rows(table, decimals)
    return printf_rows(table, decimals) if text is None else text


def _digit_table(lead: bool, units: bool) -> np.ndarray:
    """(10000,) uint32 whose bytes are the four decimal digits of each index (ASCII, most
    significant first): zero-padded, or with ``lead`` the leading zeros ``PAD`` (all four
    for 0 unless ``units``: then the units digit "0" stays)."""
    value = np.arange(10000)[:, None]
    place = 10 ** np.arange(3, -1, -1)
    text = (value // place % 10 + ord("0")).astype(np.uint8)
    if lead:
        text[(value < place) & ~((place == 1) & units)] = PAD
    return np.ascontiguousarray(text).view("<u4")[:, 0]


DIGITS = _digit_table(lead=False, units=False)
"""Four zero-padded digits per index 0 to 9999 (:func:`_digit_table`)."""
LEADING = _digit_table(lead=True, units=False)
"""The same with the leading zeros ``PAD``, 0 all ``PAD``: a number's higher groups."""
UNITS = _digit_table(lead=True, units=True)
"""The same with the units digit of 0 kept: a number's lowest group (0 prints "0")."""


class _Field:
    """One column's bytes: a sign (``PAD`` for none), the integer digits (leading zeros
    ``PAD``, the units digit always) and ``places`` decimals after a point; ``count`` (R,)
    the absolute values in units of their last decimal, ``negative`` their signs. Digits
    are looked up four at a time (:data:`DIGITS`)."""

    def __init__(self, count: np.ndarray, negative: np.ndarray, places: int) -> None:
        self.count, self.negative, self.places = count, negative, places
        self.whole = count // 10**places if places else count
        self.groups = max(1, -(-len(str(int(self.whole.max(initial=0)))) // 4))
        self.tail = -(-places // 4)
        self.width = 1 + 4 * self.groups + (1 + places if places else 0)

    def write(self, out: np.ndarray) -> None:
        """Fill ``out`` (R, ``width``) uint8 with the column's bytes."""
        rows = self.count.size
        out[:, 0] = np.where(self.negative, ord("-"), PAD)
        words = np.empty((rows, self.groups), dtype="<u4")
        higher_zero = np.ones(rows, dtype=bool)
        for g in range(self.groups - 1, -1, -1):  # the most significant group first
            value = self.whole // 10 ** (4 * g) % 10000 if g else self.whole % 10000
            words[:, self.groups - 1 - g] = np.where(
                higher_zero, (UNITS if g == 0 else LEADING)[value], DIGITS[value])
            higher_zero &= value == 0
        out[:, 1:1 + 4 * self.groups] = words.view(np.uint8)
        if not self.places:
            return
        fraction = self.count % 10**self.places
        decimals = np.empty((rows, self.tail), dtype="<u4")
        for g in range(self.tail - 1, -1, -1):
            value = fraction // 10 ** (4 * g) % 10000 if g else fraction % 10000
            decimals[:, self.tail - 1 - g] = DIGITS[value]
        out[:, 1 + 4 * self.groups] = ord(".")
        out[:, 2 + 4 * self.groups:] = decimals.view(np.uint8)[:, 4 * self.tail - self.places:]
