"""``swarm_bridge.link.boot_clock``: duplicated and reordered messages are stale, a boot
clock that restarts is a reboot, and stragglers from before a reboot are stale; the link
drops stale fixes and counts reboots."""

from __future__ import annotations

import time

import pytest
from link_support import link_to_udp_autopilot
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.link.boot_clock import REORDER_WINDOW, BootClock, Stamp


def test_newer_is_new_and_a_duplicate_or_an_older_one_is_stale() -> None:
    clock = BootClock()
    assert clock.stamp("GLOBAL_POSITION_INT", 100.00, at=0.0) is Stamp.NEW
    assert clock.stamp("GLOBAL_POSITION_INT", 100.02, at=0.02) is Stamp.NEW
    assert clock.stamp("GLOBAL_POSITION_INT", 100.02, at=0.03) is Stamp.STALE  # duplicate
    assert clock.stamp("GLOBAL_POSITION_INT", 100.01, at=0.04) is Stamp.STALE  # overtaken
    assert clock.newest == 100.02 and not clock.reboots


def test_each_message_type_has_its_own_order() -> None:
    clock = BootClock()
    assert clock.stamp("ATTITUDE", 50.0, at=0.0) is Stamp.NEW
    assert clock.stamp("GLOBAL_POSITION_INT", 50.0, at=0.0) is Stamp.NEW  # same ms, other type
    assert clock.stamp("SYSTEM_TIME", 49.5, at=0.0) is Stamp.NEW  # within the window
    assert clock.newest == 50.0


def test_a_boot_clock_far_behind_is_a_reboot_and_restarts_the_order() -> None:
    clock = BootClock()
    clock.stamp("GLOBAL_POSITION_INT", 300.0, at=10.0)
    clock.stamp("SYSTEM_TIME", 300.1, at=10.1)
    assert clock.stamp("SYSTEM_TIME", 0.4, at=11.0) is Stamp.REBOOT
    reboot = clock.reboots[-1]
    assert (reboot.before, reboot.after, reboot.at) == (300.1, 0.4, 11.0)
    assert clock.stamp("GLOBAL_POSITION_INT", 0.45, at=11.05) is Stamp.NEW
    assert clock.newest == 0.45


def test_stragglers_from_before_a_reboot_are_stale_not_a_second_reboot() -> None:
    clock = BootClock()
    clock.stamp("GLOBAL_POSITION_INT", 300.0, at=10.0)
    assert clock.stamp("GLOBAL_POSITION_INT", 0.1, at=10.2) is Stamp.REBOOT
    assert clock.stamp("GLOBAL_POSITION_INT", 299.98, at=10.25) is Stamp.STALE
    assert clock.stamp("GLOBAL_POSITION_INT", 0.2, at=10.3) is Stamp.NEW
    assert len(clock.reboots) == 1
    # a second real reboot much later is seen
    clock.stamp("GLOBAL_POSITION_INT", 60.0, at=70.0)
    assert clock.stamp("GLOBAL_POSITION_INT", 0.1, at=70.0 + 2 * REORDER_WINDOW) \
        is Stamp.REBOOT
    assert len(clock.reboots) == 2


@pytest.mark.protocol
def test_the_link_drops_stale_fixes_and_counts_a_reboot() -> None:
    with link_to_udp_autopilot() as (link, send_one):

        def send(*messages: object) -> None:
            for msg in messages:
                send_one(msg)
            deadline = time.monotonic() + 5.0
            expected = link.stats.received + len(messages)
            while link.stats.received < expected and time.monotonic() < deadline:
                link.poll()
                time.sleep(0.005)

        def fix(boot_ms: int, north_cm_s: int) -> object:
            return mavlink.MAVLink_global_position_int_message(
                boot_ms, -353632610, 1491652300, 584000, 5000, north_cm_s, 0, 0, 0)

        send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR,
                                               mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3, 3))
        send(fix(200_000, 100), fix(200_040, 140))
        send(fix(200_040, 140), fix(200_020, 120))  # a duplicate, then one overtaken
        assert link.fix is not None and link.fix.time_boot == pytest.approx(200.04)
        assert link.stats.stale_fixes == 2 and link.reboots == 0
        send(mavlink.MAVLink_system_time_message(0, 1_500))  # the boot clock restarted
        assert link.reboots == 1
        send(fix(1_520, 10))
        assert link.fix.time_boot == pytest.approx(1.52)
        assert link.stats.stale_fixes == 2
