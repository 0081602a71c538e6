"""``swarm_bridge.link.vertical``: the down velocity from the altitude converges to the
altitude rate under a biased, quantised reported velocity; gaps, altitude jumps and
reboots reset it; duplicates are skipped and non-finite input rejected; the link's fixes
carry the estimate."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.frames import GlobalFix
from swarm_bridge.link import MavlinkLink
from swarm_bridge.link.vertical import TIME_CONSTANT, VerticalVelocity

RATE = 20.0  # Hz of the synthetic fixes


def altitude_at(t: float) -> float:
    """m up: a hover at 20 m with a slow weave and a creep of 3.5 mm/s."""
    return 20.0 + 0.5 * math.sin(0.3 * t) + 0.0035 * t


def climb_at(t: float) -> float:
    """m/s up: the rate of :func:`altitude_at`."""
    return 0.15 * math.cos(0.3 * t) + 0.0035


def fly(filt: VerticalVelocity, start: float, seconds: float, bias_down: float,
        boot0: float = 100.0) -> list[tuple[float, float]]:
    """Feed ``filt`` fixes at :data:`RATE` from ``start`` s for ``seconds``: the altitude
    in whole mm, the reported down velocity biased by ``bias_down`` m/s and in whole
    cm/s, as GLOBAL_POSITION_INT gives them; (time, estimate - true down velocity)."""
    errors = []
    for k in range(round(seconds * RATE)):
        t = start + k / RATE
        alt = round(altitude_at(t) * 1000.0) / 1000.0
        reported = round((-climb_at(t) + bias_down) * 100.0) / 100.0
        down = filt.update(alt, reported, boot0 + t)
        assert down is not None
        errors.append((t, down + climb_at(t)))
    return errors


def test_a_biased_quantised_velocity_converges_to_the_altitude_rate() -> None:
    filt = VerticalVelocity()
    errors = fly(filt, 0.0, 40.0, bias_down=0.25)
    assert abs(errors[0][1]) > 0.2  # the first fix has only the reported velocity
    settled = [abs(e) for t, e in errors if t > 8.0 * TIME_CONSTANT]
    assert max(settled) < 0.01  # the quantisation's 1 cm/s steps are gone too
    assert filt.bias == pytest.approx(-0.25, abs=0.01)  # up: the report reads 0.25 too low
    assert filt.resets == 0


def test_a_creep_below_the_reported_resolution_is_seen() -> None:
    filt = VerticalVelocity()
    down = None
    for k in range(round(40.0 * RATE)):
        t = k / RATE
        down = filt.update(round((20.0 + 0.0035 * t) * 1000.0) / 1000.0, 0.0, t)
    assert down == pytest.approx(-0.0035, abs=0.001)  # NED: a climb is negative


def test_a_change_of_the_bias_is_followed() -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 30.0, bias_down=0.1)
    errors = fly(filt, 30.0, 30.0, bias_down=-0.2)
    assert max(abs(e) for t, e in errors if t > 30.0 + 8.0 * TIME_CONSTANT) < 0.01


def test_a_duplicate_or_reordered_fix_is_skipped() -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 20.0, bias_down=0.2)
    state = (filt.altitude, filt.bias, filt.time, filt.down)
    assert filt.update(altitude_at(19.95) + 5.0, 3.0, filt.time) == state[3]  # duplicate
    assert filt.update(altitude_at(19.5), 3.0, filt.time - 0.5) == state[3]  # reordered
    assert (filt.altitude, filt.bias, filt.time, filt.down) == state
    assert filt.skipped == 2 and filt.resets == 0


def test_a_gap_restarts_the_altitude_and_keeps_the_bias() -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 30.0, bias_down=0.2)
    bias = filt.bias
    errors = fly(filt, 35.0, 5.0, bias_down=0.2)  # 5 s of telemetry lost
    assert filt.resets == 1
    assert filt.bias == pytest.approx(bias, abs=0.01)
    assert max(abs(e) for _, e in errors) < 0.02


def test_an_altitude_jump_restarts_the_altitude_without_a_velocity_spike() -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 30.0, bias_down=0.2)
    t = 30.0
    down = filt.update(altitude_at(t) + 4.0, -climb_at(t) + 0.2, 100.0 + t)  # an EKF reset
    assert filt.resets == 1
    assert down is not None and abs(down + climb_at(t)) < 0.02
    assert filt.altitude == pytest.approx(altitude_at(t) + 4.0)


def test_a_reboot_forgets_the_bias() -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 30.0, bias_down=0.2)
    assert abs(filt.bias) > 0.1
    down = filt.update(20.0, 0.3, 2.0)  # the boot clock went from 130 s back to 2 s
    assert filt.resets == 1 and filt.bias == 0.0
    assert down == 0.3  # the reported velocity until the bias is learnt again
    assert filt.update(20.0, 0.3, 2.05) is not None and filt.skipped == 0


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 1.0), (20.0, math.inf, 1.0),
                                 (20.0, 0.0, math.nan)])
def test_non_finite_input_is_rejected_and_counted(bad: tuple[float, float, float]) -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 10.0, bias_down=0.2)
    state = (filt.altitude, filt.bias, filt.time, filt.down)
    assert filt.update(*bad) is None
    assert filt.rejected == 1
    assert (filt.altitude, filt.bias, filt.time, filt.down) == state
    fix = GlobalFix(lat=1.0, lon=2.0, alt=bad[0], relative_alt=0.0,
                    velocity_ned=np.array((0.1, 0.2, bad[1])), time_boot=bad[2])
    assert filt.fix(fix) is fix  # the link's own check counts it as a bad fix


def test_a_fix_keeps_its_horizontal_velocity_and_gets_the_estimate() -> None:
    filt = VerticalVelocity()
    fly(filt, 0.0, 20.0, bias_down=0.2)
    fix = GlobalFix(lat=1.0, lon=2.0, alt=altitude_at(20.0), relative_alt=3.0,
                    velocity_ned=np.array((0.5, -0.25, -climb_at(20.0) + 0.2)),
                    time_boot=120.0)
    out = filt.fix(fix)
    assert out.velocity_ned[:2].tolist() == [0.5, -0.25]
    assert out.velocity_ned[2] == pytest.approx(-climb_at(20.0), abs=0.01)
    assert (out.lat, out.lon, out.alt, out.relative_alt, out.time_boot) == \
        (fix.lat, fix.lon, fix.alt, fix.relative_alt, fix.time_boot)


@pytest.mark.parametrize("kwargs", [{"time_constant": 0.0}, {"max_gap": -1.0},
                                    {"time_constant": 1.0, "max_gap": 1.0}])
def test_unstable_or_meaningless_settings_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="stability"):
        VerticalVelocity(**kwargs)


@pytest.mark.protocol
def test_the_link_fix_carries_the_altitude_rate() -> None:
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    autopilot.settimeout(5.0)
    link = MavlinkLink(f"udpout:127.0.0.1:{autopilot.getsockname()[1]}")
    try:
        _, companion = autopilot.recvfrom(2048)  # the link's first heartbeat
        enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        heartbeat = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4, 3)
        autopilot.sendto(bytes(heartbeat.pack(enc)), companion)
        # 30 s of boot time at 20 Hz: climbing 5 mm/s, reported vz 0 cm/s
        fixes = 600
        for k in range(fixes):
            fix = mavlink.MAVLink_global_position_int_message(
                1000 + 50 * k, -353632610, 1491652300, 584000 + k // 4, 5000 + k // 4,
                0, 0, 0, 0)
            autopilot.sendto(bytes(fix.pack(enc)), companion)
            if k % 50 == 49:
                link.poll()
        deadline = time.monotonic() + 10.0
        while link.stats.counts.get("GLOBAL_POSITION_INT", 0) < fixes \
                and time.monotonic() < deadline:
            link.poll()
            time.sleep(0.005)
        assert link.stats.counts.get("GLOBAL_POSITION_INT", 0) == fixes
        assert link.fix is not None
        assert link.fix.velocity_ned[2] == pytest.approx(-0.005, abs=0.001)
    finally:
        link.close()
        autopilot.close()
