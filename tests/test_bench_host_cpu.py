"""The machine's CPU shares (busy, idle, steal) from /proc/stat for the capacity benchmark."""

from pathlib import Path

import pytest

from swarm_bridge.bench.host_cpu import CpuTimes, parse_proc_stat, read_cpu_times, shares_between

STAT = """cpu  4624606 456128 411679 2880772 18967 0 100158 856363 0 0
cpu0 2312303 228064 205839 1440386 9483 0 50079 428181 0 0
intr 1 2 3
"""


def test_the_aggregate_line_is_split_into_busy_idle_and_steal() -> None:
    times = parse_proc_stat(STAT)
    assert times == CpuTimes(busy=4624606 + 456128 + 411679 + 0 + 100158,
                             idle=2880772 + 18967, steal=856363)


def test_a_kernel_without_the_steal_field_reads_as_none_stolen() -> None:
    assert parse_proc_stat("cpu 10 0 5 100\n").steal == 0


def test_text_without_an_aggregate_line_is_refused() -> None:
    with pytest.raises(ValueError):
        parse_proc_stat("cpu0 1 2 3 4 5 6 7 8\n")


def test_shares_over_a_window_sum_to_one_and_give_the_stolen_part() -> None:
    before = CpuTimes(busy=100, idle=100, steal=0)
    after = CpuTimes(busy=160, idle=120, steal=20)
    shares = shares_between(before, after)
    assert shares is not None
    assert (shares.busy, shares.idle, shares.steal) == pytest.approx((0.6, 0.2, 0.2))


def test_no_shares_without_both_readings_or_without_time_between() -> None:
    times = CpuTimes(busy=1, idle=1, steal=1)
    assert shares_between(None, times) is None
    assert shares_between(times, times) is None


def test_an_unreadable_stat_file_gives_none(tmp_path: Path) -> None:
    assert read_cpu_times(tmp_path / "missing") is None
