"""Signing timestamps: 48-bit counts of 10 µs since 2015-01-01 00:00 UTC (MAVLink 2).

A receiver rejects a stream's packet whose timestamp is not above the last one it
accepted from that (sysid, compid, link id), so a sender must never go backwards, even
after a restart on a computer without a real-time clock. :class:`TimestampStore` keeps the
last timestamp in a small file and starts at ``max(now, stored + 1)``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

EPOCH_2015 = 1420070400
"""UNIX time of 2015-01-01 00:00 UTC, s."""
UNITS_PER_SECOND = 100_000


def signing_timestamp(unix_time: float) -> int:
    """The signing timestamp (10 µs units since 2015) of ``unix_time`` (s); 0 before 2015."""
    return max(0, int((unix_time - EPOCH_2015) * UNITS_PER_SECOND))


class TimestampStore:
    """The last signing timestamp a sender used, kept in ``path`` (one decimal integer).

    A missing or unreadable file counts as 0: the wall clock alone then decides.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def load(self) -> int:
        """The stored timestamp (0 if none)."""
        try:
            return max(0, int(self.path.read_text().strip()))
        except (OSError, ValueError):
            return 0

    def initial(self, unix_time: float | None = None) -> int:
        """The timestamp to start signing with: ``max(now, stored + 1)``."""
        now = signing_timestamp(time.time() if unix_time is None else unix_time)
        return max(now, self.load() + 1)

    def save(self, timestamp: int) -> None:
        """Record ``timestamp`` (atomically: a crash leaves the old or the new value)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(f"{int(timestamp)}\n")
        os.replace(tmp, self.path)
