"""Exception classes of swarm-bridge.

Each subclasses the built-in that fits, so callers can catch either the precise class or
the built-in one (as python-control does with ``ControlArgument(TypeError)``).
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type or impossible.

    The message names the file, the key and what was expected.
    """

    def __init__(self, source: str, key: str, expected: str, got: object = None) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        self.got = got
        detail = "" if got is None else f" (got {got!r})"
        super().__init__(f"{source}: {key}: expected {expected}{detail}")
