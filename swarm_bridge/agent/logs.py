"""The agent's logger: every line names the agent; repeated warnings are rate-limited."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any


class AgentLog(logging.LoggerAdapter):
    """Prefixes each message with ``[<name>]`` (``name`` is read at each call)."""

    def __init__(self, logger: logging.Logger, name: Callable[[], str]) -> None:
        super().__init__(logger, {})
        self._name = name
        self._last: dict[str, float] = {}

    def process(self, msg: Any, kwargs: Any) -> tuple[Any, Any]:
        return f"[{self._name()}] {msg}", kwargs

    def every(self, key: str, seconds: float, fmt: str, *args: Any) -> bool:
        """A warning, at most once per ``seconds`` (monotonic) for each ``key``; True if
        this one was logged."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < seconds:
            return False
        self._last[key] = now
        self.warning(fmt, *args)
        return True
