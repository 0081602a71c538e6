"""Typed configuration sections: the base every section derives from, and shared constraints.

A section is a frozen :class:`msgspec.Struct` that refuses unknown keys. Each field's type
carries its constraint as a :class:`msgspec.Meta` (``Annotated[float, positive()]``), and
that Meta's ``extra["expected"]`` holds the phrase the loader reports when a value breaks
it ("a finite distance > 0"); the unit of each field is in the comment beside it. msgspec
does the checking (strict types: ``1`` is not ``true``, ``"12"`` is not a number; NaN
fails every numeric constraint) and names the failing path, ``$.flock.d``, which
:mod:`swarm_bridge.config` turns into ``file: flock.d: expected ...``.

This module imports only msgspec, so that each package (``flock``, ``share``, ``agent``,
``sitl``) defines its own section beside the code it configures, and the loader imports
them from there, never the other way round.
"""

from __future__ import annotations

import sys
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

FLOAT_MAX = sys.float_info.max
"""An upper bound that refuses only infinity: msgspec has no ``finite`` constraint."""


class Section(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Base of every config section: immutable, keyword-only, unknown keys refused."""


def check(expected: str, **constraints: Any) -> Meta:
    """A msgspec constraint (``gt``, ``ge``, ``lt``, ``le``, ``pattern``, ...) with the
    phrase the loader reports when a value breaks it."""
    return Meta(extra={"expected": expected}, **constraints)


def one_of(*values: str) -> Any:
    """The type of a choice among ``values``, reported as "one of a, b, c" in this order."""
    return Annotated[Literal[values], check("one of " + ", ".join(values))]


def positive(expected: str = "a finite value > 0") -> Meta:
    """A finite number > 0."""
    return check(expected, gt=0.0, le=FLOAT_MAX)


def non_negative(expected: str) -> Meta:
    """A finite number >= 0."""
    return check(expected, ge=0.0, le=FLOAT_MAX)


Finite = Annotated[float, check("a finite number", ge=-FLOAT_MAX, le=FLOAT_MAX)]
"""Any finite number (no NaN, no infinity)."""
