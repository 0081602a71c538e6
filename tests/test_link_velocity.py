"""``swarm_bridge.link.velocity``: the fix's velocity converges to the rate of its position
under a biased, quantised reported velocity, on every NED axis; gaps, position jumps and
reboots reset it; duplicates are skipped and non-finite input rejected; the link's fixes
carry the estimate."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from link_support import link_to_udp_autopilot
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.frames import ENU_TO_NED, GlobalFix, SwarmFrame
from swarm_bridge.link.velocity import TIME_CONSTANT, FixVelocity, displacement_ned

RATE = 20.0  # Hz of the synthetic fixes
FRAME = SwarmFrame.from_origin((47.397742, 8.545594, 488.0))
SETTLED = 8.0 * TIME_CONSTANT  # s after which the bias is learnt


def position_at(t: float) -> np.ndarray:
    """ENU m: a slow weave about a hover at 20 m, creeping up 3.5 mm/s."""
    return np.array([3.0 * math.sin(0.2 * t), 2.0 * math.cos(0.25 * t),
                     20.0 + 0.5 * math.sin(0.3 * t) + 0.0035 * t])


def velocity_at(t: float) -> np.ndarray:
    """NED m/s: the rate of :func:`position_at`."""
    enu = np.array([0.6 * math.cos(0.2 * t), -0.5 * math.sin(0.25 * t),
                    0.15 * math.cos(0.3 * t) + 0.0035])
    return ENU_TO_NED @ enu


def fix_at(t: float, bias_ned: np.ndarray, boot0: float = 100.0) -> GlobalFix:
    """GLOBAL_POSITION_INT at ``t`` in SI, in its integers' resolution (1e-7 deg, mm,
    cm/s), the reported velocity off by ``bias_ned`` m/s."""
    lat, lon, alt = FRAME.to_geodetic(position_at(t))
    reported = np.round((velocity_at(t) + bias_ned) * 100.0) / 100.0
    return GlobalFix(lat=round(lat * 1e7) * 1e-7, lon=round(lon * 1e7) * 1e-7,
                     alt=round(alt * 1000.0) / 1000.0, relative_alt=0.0,
                     velocity_ned=reported, time_boot=boot0 + t)


def fly(filt: FixVelocity, start: float, seconds: float, bias_ned: tuple[float, ...],
        ) -> list[tuple[float, np.ndarray]]:
    """Feed ``filt`` fixes at :data:`RATE` from ``start`` s for ``seconds``; (time,
    estimate - true velocity (NED m/s)) of each."""
    errors = []
    for k in range(round(seconds * RATE)):
        t = start + k / RATE
        out = filt.fix(fix_at(t, np.array(bias_ned)))
        errors.append((t, out.velocity_ned - velocity_at(t)))
    return errors


def worst(errors: list[tuple[float, np.ndarray]], after: float) -> float:
    """m/s: the largest error on any axis after ``after`` s (the estimate's rate carries
    2 w times the innovation, which the 1e-7 deg and mm steps of the fixes put at up to
    about 1 cm/s)."""
    return max(float(np.abs(e).max()) for t, e in errors if t > after)


def mean_error(errors: list[tuple[float, np.ndarray]], after: float) -> float:
    """m/s: the largest mean error of an axis after ``after`` s."""
    return float(np.abs(np.mean([e for t, e in errors if t > after], axis=0)).max())


def test_the_displacement_is_the_local_ned_step() -> None:
    before, after = np.array([1.0, 2.0, 20.0]), np.array([1.7, 1.4, 19.2])
    step = displacement_ned(FRAME.to_geodetic(before), FRAME.to_geodetic(after))
    assert step == pytest.approx((ENU_TO_NED @ (after - before)).tolist(), abs=1e-6)
    # across the antimeridian: 179.9999999 E to 179.9999999 W is two 1e-7 deg steps east
    assert displacement_ned((0.0, 179.9999999, 0.0), (0.0, -179.9999999, 0.0))[1] == \
        pytest.approx(0.0223, abs=1e-4)


def test_a_biased_quantised_velocity_converges_to_the_position_rate() -> None:
    filt = FixVelocity()
    errors = fly(filt, 0.0, 40.0, bias_ned=(0.3, -0.2, 0.25))
    assert float(np.abs(errors[0][1]).max()) > 0.2  # the first fix: the reported velocity
    assert mean_error(errors, SETTLED) < 0.002  # the 1 cm/s steps of the report are gone
    assert worst(errors, SETTLED) < 0.03
    assert filt.bias == pytest.approx([0.3, -0.2, 0.25], abs=0.01)
    assert filt.resets == 0


def test_a_creep_below_the_reported_resolution_is_seen() -> None:
    filt = FixVelocity()
    estimates = []
    for k in range(round(40.0 * RATE)):
        t = k / RATE
        lat, lon, alt = FRAME.to_geodetic(np.array([0.004 * t, 0.0, 20.0 + 0.0035 * t]))
        velocity = filt.update((round(lat * 1e7) * 1e-7, round(lon * 1e7) * 1e-7,
                                round(alt * 1000.0) / 1000.0), (0.0, 0.0, 0.0), t)
        if t > 20.0:
            estimates.append(velocity)
    # NED: the creep east and up; one 1e-7 deg east step (8 mm here) takes 2 s
    assert np.mean(estimates, axis=0) == pytest.approx([0.0, 0.004, -0.0035], abs=0.0005)


def test_a_change_of_the_bias_is_followed() -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 30.0, bias_ned=(0.1, 0.1, 0.1))
    errors = fly(filt, 30.0, 30.0, bias_ned=(-0.3, 0.2, -0.2))
    assert worst(errors, 30.0 + SETTLED) < 0.03
    assert mean_error(errors, 30.0 + SETTLED) < 0.002


def test_a_duplicate_or_reordered_fix_is_skipped() -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 20.0, bias_ned=(0.2, 0.2, 0.2))
    assert filt.time is not None
    state = (list(filt.offset), list(filt.bias), filt.time, list(filt.velocity))
    jumped = (47.0, 8.0, 600.0)
    assert filt.update(jumped, (3.0, 3.0, 3.0), filt.time) == state[3]  # duplicate
    assert filt.update(jumped, (3.0, 3.0, 3.0), filt.time - 0.5) == state[3]  # reordered
    assert (filt.offset, filt.bias, filt.time, filt.velocity) == state
    assert filt.skipped == 2 and filt.resets == 0
    errors = fly(filt, 20.05, 1.0, bias_ned=(0.2, 0.2, 0.2))  # and it goes on as before
    assert worst(errors, 0.0) < 0.03 and filt.resets == 0


def test_a_gap_restarts_the_position_and_keeps_the_bias() -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 30.0, bias_ned=(0.2, -0.2, 0.2))
    bias = list(filt.bias)
    errors = fly(filt, 35.0, 5.0, bias_ned=(0.2, -0.2, 0.2))  # 5 s of telemetry lost
    assert filt.resets == 1
    assert filt.bias == pytest.approx(bias, abs=0.01)
    assert worst(errors, 0.0) < 0.03


def test_a_swinging_bias_does_not_become_a_position_drift() -> None:
    # the PX4 SIH's: +-0.2 m/s over about 30 s; the estimate integrates to the position
    filt = FixVelocity()
    travelled = np.zeros(3)
    for k in range(round(90.0 * RATE)):
        t = k / RATE
        swing = 0.2 * math.sin(2.0 * math.pi * t / 30.0)
        out = filt.fix(fix_at(t, np.array((swing, -swing, swing))))
        if t >= 10.0:
            travelled += out.velocity_ned / RATE
    moved = ENU_TO_NED @ (position_at(90.0 - 1.0 / RATE) - position_at(10.0 - 1.0 / RATE))
    assert travelled == pytest.approx(moved.tolist(), abs=0.05)


def test_a_position_jump_restarts_the_position_without_a_velocity_spike() -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 30.0, bias_ned=(0.2, 0.2, 0.2))
    t = 30.0
    fix = fix_at(t, np.array((0.2, 0.2, 0.2)))
    jumped = GlobalFix(lat=fix.lat, lon=fix.lon, alt=fix.alt + 4.0, relative_alt=0.0,
                       velocity_ned=fix.velocity_ned, time_boot=fix.time_boot)  # EKF reset
    out = filt.fix(jumped)
    assert filt.resets == 1
    assert float(np.abs(out.velocity_ned - velocity_at(t)).max()) < 0.02
    errors = fly(filt, 30.05, 2.0, bias_ned=(0.2, 0.2, 0.2))  # the jump stays behind
    assert filt.resets == 2  # and back: the synthetic altitude returns by 4 m at once
    assert worst(errors, 30.1) < 0.02


def test_a_reboot_forgets_the_bias() -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 30.0, bias_ned=(0.2, 0.2, 0.2))
    assert min(abs(b) for b in filt.bias) > 0.1
    point = FRAME.to_geodetic(position_at(0.0))
    out = filt.update(point, (0.1, 0.2, 0.3), 2.0)  # the boot clock from 130 s back to 2 s
    assert filt.resets == 1 and filt.bias == [0.0, 0.0, 0.0]
    assert out == [0.1, 0.2, 0.3]  # the reported velocity until the bias is learnt again
    assert filt.update(point, (0.1, 0.2, 0.3), 2.05) is not None and filt.skipped == 0


@pytest.mark.parametrize("bad", [
    ((math.nan, 8.0, 500.0), (0.0, 0.0, 0.0), 1.0),
    ((47.0, 8.0, math.inf), (0.0, 0.0, 0.0), 1.0),
    ((47.0, 8.0, 500.0), (0.0, math.nan, 0.0), 1.0),
    ((47.0, 8.0, 500.0), (0.0, 0.0, 0.0), math.nan),
])
def test_non_finite_input_is_rejected_and_counted(
        bad: tuple[tuple[float, float, float], tuple[float, float, float], float]) -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 10.0, bias_ned=(0.2, 0.2, 0.2))
    state = (list(filt.offset), list(filt.bias), filt.time, list(filt.velocity))
    assert filt.update(*bad) is None
    assert filt.rejected == 1
    assert (filt.offset, filt.bias, filt.time, filt.velocity) == state
    (lat, lon, alt), reported, boot = bad
    fix = GlobalFix(lat=lat, lon=lon, alt=alt, relative_alt=0.0,
                    velocity_ned=np.array(reported), time_boot=boot)
    assert filt.fix(fix) is fix  # (the link's own check counts it as a bad fix first)


def test_a_fix_gets_the_estimate_and_keeps_the_rest() -> None:
    filt = FixVelocity()
    fly(filt, 0.0, 20.0, bias_ned=(0.2, 0.2, 0.2))
    fix = fix_at(20.0, np.array((0.2, 0.2, 0.2)))
    out = filt.fix(fix)
    assert out.velocity_ned == pytest.approx(velocity_at(20.0), abs=0.01)
    assert (out.lat, out.lon, out.alt, out.relative_alt, out.time_boot) == \
        (fix.lat, fix.lon, fix.alt, fix.relative_alt, fix.time_boot)


def test_the_links_fix_of_its_values_is_the_fix_of_its_fix() -> None:
    # the link builds one fix per message from its SI values (fix_of); fix() takes a fix
    by_fix, by_values = FixVelocity(), FixVelocity()
    for k in range(round(12.0 * RATE)):
        t = k / RATE + (3.0 if k > 100 else 0.0) - (0.2 if k == 150 else 0.0)  # gap, reorder
        fix = fix_at(t, np.array((0.2, -0.1, 0.1)))
        north, east, down = fix.velocity_ned.tolist()
        one = by_fix.fix(fix)
        other = by_values.fix_of((fix.lat, fix.lon, fix.alt, fix.relative_alt, north, east,
                                  down, fix.time_boot))
        assert (one.lat, one.lon, one.alt, one.relative_alt, one.time_boot) == \
            (other.lat, other.lon, other.alt, other.relative_alt, other.time_boot)
        assert one.velocity_ned.tolist() == other.velocity_ned.tolist()
    assert (by_fix.resets, by_fix.skipped) == (by_values.resets, by_values.skipped) == (1, 1)


@pytest.mark.parametrize("kwargs", [{"time_constant": 0.0}, {"max_gap": -1.0},
                                    {"time_constant": 1.0, "max_gap": 1.0}])
def test_unstable_or_meaningless_settings_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="stability"):
        FixVelocity(**kwargs)


@pytest.mark.protocol
def test_the_link_fix_carries_the_position_rate() -> None:
    with link_to_udp_autopilot() as (link, send):
        send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4, 3))
        # 30 s of boot time at 20 Hz: climbing 5 mm/s, reported vz 0 cm/s
        fixes = 600
        for k in range(fixes):
            send(mavlink.MAVLink_global_position_int_message(
                1000 + 50 * k, -353632610, 1491652300, 584000 + k // 4, 5000 + k // 4,
                0, 0, 0, 0))
            if k % 50 == 49:
                link.poll()
        deadline = time.monotonic() + 10.0
        while link.stats.counts.get("GLOBAL_POSITION_INT", 0) < fixes \
                and time.monotonic() < deadline:
            link.poll()
            time.sleep(0.005)
        assert link.stats.counts.get("GLOBAL_POSITION_INT", 0) == fixes
        assert link.fix is not None
        assert link.fix.velocity_ned == pytest.approx([0.0, 0.0, -0.005], abs=0.001)
