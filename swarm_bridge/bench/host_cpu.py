"""How the whole machine's CPU time was spent over a benchmark window, from ``/proc/stat``.

On a virtual machine the host may run other guests on the same physical cores: the time
a virtual CPU was ready but not run is *steal* (``/proc/stat``'s eighth field, see
``proc(5)``). A capacity figure taken while a third of the CPU was stolen measures the
host, not the code, so the capacity benchmark reports the steal beside the load.
"""

from __future__ import annotations

from pathlib import Path

import msgspec

PROC_STAT = Path("/proc/stat")


class CpuTimes(msgspec.Struct, frozen=True):
    """Cumulative CPU time of all CPUs, in clock ticks (USER_HZ), since boot."""

    busy: int
    """user + nice + system + irq + softirq."""
    idle: int
    """idle + iowait."""
    steal: int

    @property
    def total(self) -> int:
        return self.busy + self.idle + self.steal


class CpuShares(msgspec.Struct, frozen=True):
    """Shares (0-1) of the machine's CPU time over a window; they sum to 1."""

    busy: float
    idle: float
    steal: float


def parse_proc_stat(text: str) -> CpuTimes:
    """The aggregate ``cpu`` line of ``/proc/stat`` text; ValueError if there is none."""
    for line in text.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu":
            values = [int(v) for v in fields[1:9]] + [0] * max(0, 9 - len(fields))
            user, nice, system, idle, iowait, irq, softirq, steal = values[:8]
            return CpuTimes(busy=user + nice + system + irq + softirq, idle=idle + iowait,
                            steal=steal)
    raise ValueError("no aggregate cpu line in /proc/stat")


def read_cpu_times(path: Path = PROC_STAT) -> CpuTimes | None:
    """The machine's CPU times now, or None where ``/proc/stat`` cannot be read."""
    try:
        return parse_proc_stat(path.read_text())
    except (OSError, ValueError):
        return None


def shares_between(before: CpuTimes | None, after: CpuTimes | None) -> CpuShares | None:
    """How the CPU time between two readings was spent, or None without both readings
    or without any time between them."""
    if before is None or after is None:
        return None
    total = after.total - before.total
    if total <= 0:
        return None
    return CpuShares(busy=(after.busy - before.busy) / total,
                     idle=(after.idle - before.idle) / total,
                     steal=(after.steal - before.steal) / total)
