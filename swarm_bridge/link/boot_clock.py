"""The autopilot's boot clock as its messages stamp it (``time_boot_ms``): stale and
duplicated messages, and reboots.

A lossy radio or UDP link delivers some datagrams twice or out of order. A message whose
boot time is not newer than the last one of its type is stale: a duplicate, or one
overtaken by a newer message; the link must not use it (an older position would move the
vehicle back in time). A boot time that goes back by more than :data:`REORDER_WINDOW`
below the newest seen (of any type) is not a late datagram but a new boot: the autopilot
restarted (power cycle, watchdog, a reboot command). For :data:`REORDER_WINDOW` seconds
after a reboot, a message stamped near the old clock's end is a straggler from before it
and is stale too. (``time_boot_ms`` wraps after 49.7 days; a wrap reads as a reboot.)

Times: seconds of the autopilot's boot clock; ``at`` arguments are the receiver's
monotonic seconds.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

REORDER_WINDOW = 1.0
"""s: how far behind the newest boot time a late datagram may be; farther is a reboot."""


class Stamp(enum.Enum):
    """What one boot-time stamp says about its message."""

    NEW = "new"
    STALE = "stale"
    REBOOT = "reboot"


@dataclass(frozen=True)
class Reboot:
    """One reboot seen: the boot clock's last time before it and its first after (s), and
    the receiver's monotonic time (s) it was seen at."""

    before: float
    after: float
    at: float


class BootClock:
    """The newest boot time per message type and the reboots seen (see the module docstring)."""

    def __init__(self) -> None:
        self.newest: float | None = None
        """s: the newest boot time seen in any message (None before any)."""
        self.reboots: list[Reboot] = []
        self._by_type: dict[str, float] = {}

    def stamp(self, kind: str, boot: float, at: float) -> Stamp:
        """Judge a message of type ``kind`` stamped ``boot`` s after the autopilot booted,
        received at monotonic time ``at`` (s)."""
        reboots = self.reboots
        if reboots:
            last = reboots[-1]
            if at - last.at <= REORDER_WINDOW and abs(boot - last.before) <= REORDER_WINDOW:
                return _STALE
        newest = self.newest
        if newest is not None and boot < newest - REORDER_WINDOW:
            reboots.append(Reboot(newest, boot, at))
            self._by_type = {kind: boot}
            self.newest = boot
            return _REBOOT
        by_type = self._by_type
        held = by_type.get(kind)
        if held is not None and boot <= held:
            return _STALE
        by_type[kind] = boot
        if newest is None or boot > newest:
            self.newest = boot
        return _NEW


_NEW, _STALE, _REBOOT = Stamp.NEW, Stamp.STALE, Stamp.REBOOT
