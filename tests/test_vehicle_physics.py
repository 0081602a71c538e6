"""Physics of the simulated vehicles, in process (NED, SI): first-order response, tilt,
climb and speed limits, ground contact, seeded wind and GPS noise, the battery, and a
fixed physics step that neither the message rates nor the service calls change, nor a
stalled fleet loop (its missed steps are skipped, never run as one large step)."""

from __future__ import annotations

import math
import random
import statistics
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Fleet, FleetConfig, Vehicle
from vehicle_sim.fleet import DEFAULT_HOME
from vehicle_sim.physics import GRAVITY, Battery, GpsNoise, Limits, PointMass, Wind
from vehicle_sim.testing import running_fleet


def airborne(tau: float = 0.15, drag: float = 0.0, limits: Limits | None = None) -> PointMass:
    """A point mass hovering 10 m up."""
    pm = PointMass(limits or Limits(), tau=tau, drag=drag)
    pm.pos[2] = -10.0
    pm.on_ground = False
    return pm


def run(pm: PointMass, cmd: tuple[float, float, float], seconds: float, dt: float = 0.001,
        thrust: bool = True, wind: tuple[float, float] = (0.0, 0.0)) -> None:
    for _ in range(round(seconds / dt)):
        pm.step(dt, cmd, thrust, wind)


def test_first_order_acceleration_response() -> None:
    pm = airborne(tau=0.2)
    run(pm, (2.0, -1.0, 0.0), 0.2)  # one time constant
    assert math.isclose(pm.acc[0], 2.0 * (1 - math.exp(-1)), abs_tol=0.01)
    assert math.isclose(pm.acc[1], -1.0 * (1 - math.exp(-1)), abs_tol=0.01)
    run(pm, (2.0, -1.0, 0.0), 1.0)
    assert math.isclose(pm.acc[0], 2.0, abs_tol=0.01) and abs(pm.acc[2]) < 1e-9


def test_tilt_climb_and_speed_limits() -> None:
    lim = Limits(tilt=math.radians(30.0), climb_accel=6.0, speed=12.0)
    pm = airborne(limits=lim)
    run(pm, (40.0, 30.0, -50.0), 1.5)  # ten time constants
    assert math.isclose(math.hypot(pm.acc[0], pm.acc[1]), GRAVITY * math.tan(lim.tilt),
                        rel_tol=0.01)
    assert math.isclose(pm.acc[0] / pm.acc[1], 4 / 3, rel_tol=1e-6)  # direction kept
    assert math.isclose(pm.acc[2], -6.0, rel_tol=0.01)
    roll, pitch = pm.attitude()
    assert math.hypot(roll, pitch) <= lim.tilt + 0.05  # tilt that yields that acceleration
    run(pm, (40.0, 30.0, 0.0), 5.0)
    assert math.hypot(pm.vel[0], pm.vel[1]) <= 12.0 + 1e-9


def test_ground_contact_and_free_fall_when_disarmed() -> None:
    pm = airborne()
    pm.pos[2] = -5.0
    t = 0.0
    while not pm.on_ground:
        pm.step(0.001, (0.0, 0.0, 0.0), False)
        t += 0.001
        assert t < 3.0
    assert math.isclose(t, math.sqrt(2 * 5.0 / GRAVITY), abs_tol=0.01)
    assert pm.pos[2] == 0.0 and pm.vel == [0.0, 0.0, 0.0]
    run(pm, (3.0, 0.0, 2.0), 1.0)  # pushing into the ground does nothing
    assert pm.pos == [0.0, 0.0, 0.0] and pm.on_ground


def test_wind_pushes_through_drag_and_gusts_are_seeded() -> None:
    wind = Wind(speed=5.0, direction=90.0)  # from the east: blows toward the west
    assert wind.velocity == (-5.0 * math.cos(math.pi / 2), -5.0)
    pm = airborne(drag=0.5)
    run(pm, (0.0, 0.0, 0.0), 20.0, dt=0.01, wind=wind.velocity)
    assert math.isclose(pm.vel[1], -5.0, abs_tol=0.05) and abs(pm.vel[0]) < 0.05

    def gusts(seed: int) -> list[tuple[float, float]]:
        w = Wind(speed=2.0, gust=1.0, tau=1.0, rng=random.Random(seed))
        out = []
        for _ in range(20000):
            w.step(0.05)
            out.append(w.velocity)
        return out

    a, b, c = gusts(3), gusts(3), gusts(4)
    assert a == b and a != c
    north = [v[0] + 2.0 for v in a]  # mean wind from the north removed
    assert math.isclose(statistics.pstdev(north), 1.0, rel_tol=0.2)
    assert abs(statistics.fmean(north)) < 0.3


def test_gps_noise_is_seeded_with_its_sigma_and_reaches_telemetry() -> None:
    def offsets(seed: int) -> list[list[float]]:
        g = GpsNoise(sigma=1.5, tau=2.0, rng=random.Random(seed))
        out = []
        for _ in range(40000):
            g.step(0.05)
            out.append(list(g.offset))
        return out

    a = offsets(1)
    assert a == offsets(1) and a != offsets(2)
    assert math.isclose(statistics.pstdev(o[0] for o in a), 1.5, rel_tol=0.2)
    assert math.isclose(statistics.pstdev(o[2] for o in a), 2.25, rel_tol=0.2)  # 1.5 x
    v = Vehicle(1, "px4", DEFAULT_HOME, gps_noise=GpsNoise(sigma=2.0, rng=random.Random(0)))
    for _ in range(500):
        v.step()
    est = v._est_pos()
    assert v.position_ned == (0.0, 0.0, 0.0) and 0.01 < math.dist(est, v.position_ned) < 15.0


def test_battery_drains_with_current() -> None:
    b = Battery(capacity=1000.0)
    v0 = b.voltage
    for _ in range(3600):
        b.step(0.01, 10.0)  # 36 s at 10 A = 100 mAh
    assert math.isclose(b.consumed_mah, 100.0, rel_tol=1e-9)
    assert math.isclose(b.soc, 0.9, rel_tol=1e-9) and b.voltage < v0


class _Sink:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append(data)


def _flying_vehicle(dt: float) -> tuple[Vehicle, list[float], _Sink]:
    """A Copter on a fake clock, told over its receive path to take off to 4 m."""
    clock = [100.0]
    v = Vehicle(1, "ardupilot", DEFAULT_HOME, dt=dt, clock=lambda: clock[0])
    v.set_param("SIM_BOOT_TIME", 0.0)
    sink = _Sink()
    v.attach(sink, [])
    enc = mavlink.MAVLink(None, 255, 190)
    for cmd, params in ((mavlink.MAV_CMD_DO_SET_MODE, (1, 4)),
                        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                        (mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 4.0)),
                        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (30, 50_000))):
        p = [*params, *([0.0] * (7 - len(params)))]
        v.on_datagram(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p).pack(enc),
                      ("127.0.0.1", 14550))
    return v, clock, sink


def _fly(v: Vehicle, clock: list[float], seconds: float, service_every: int) -> None:
    for i in range(round(seconds / v.dt)):
        clock[0] += v.dt
        v.step()
        if i % service_every == 0:
            v.service()


def test_fixed_step_physics_is_independent_of_service_and_message_rates() -> None:
    a, ca, _ = _flying_vehicle(0.01)
    b, cb, _ = _flying_vehicle(0.01)
    _fly(a, ca, 4.0, service_every=1)
    _fly(b, cb, 4.0, service_every=7)
    assert a.altitude > 3.5
    assert a.position_ned == b.position_ned and a.velocity_ned == b.velocity_ned
    # ATTITUDE at 20 Hz whatever the physics rate: message timing follows the clock
    counts = []
    for dt in (0.02, 0.005):
        v, clock, sink = _flying_vehicle(dt)
        _fly(v, clock, 2.0, service_every=1)
        parser = mavlink.MAVLink(None)
        msgs = [m for d in sink.sent for m in parser.parse_buffer(d) or []]
        counts.append(sum(m.get_type() == "ATTITUDE" for m in msgs))
        assert v.altitude > 2.0
    assert all(39 <= n <= 41 for n in counts), counts


def test_fleet_seed_gives_each_vehicle_its_own_reproducible_disturbances() -> None:
    def sample(seed: int) -> list[list[tuple[float, float]]]:
        f = Fleet(FleetConfig(count=3, base_port=40000, seed=seed, wind=(3.0, 45.0, 1.0),
                              gps_noise=0.5))
        out = []
        for v in f.vehicles:
            seq = []
            for _ in range(50):
                v.wind.step(0.1)
                v.gps.step(0.1)
                seq.append((v.wind.velocity[0], v.gps.offset[0]))
            out.append(seq)
        return out

    a = sample(7)
    assert a == sample(7) and a != sample(8)
    assert a[0] != a[1] != a[2]


@pytest.mark.protocol
def test_a_stalled_fleet_skips_its_missed_steps_instead_of_one_large_step() -> None:
    # a vehicle falling (disarmed) from 100 m shows how far its physics advanced
    with running_fleet(1, "ardupilot") as sim:
        v = sim.vehicle(1)

        def lift() -> None:
            v.pm.pos[2], v.pm.on_ground = -100.0, False

        def state() -> tuple[float, float, float, int]:
            return v.sim_time, -v.pm.pos[2], v.pm.vel[2], sim.stats.skipped_steps

        sim.call(lift)
        t0, alt0, vz0, skipped0 = sim.call(state)
        sim.call(lambda: time.sleep(2.0))  # vehicle-sim's loop stalls for 2 s
        t1, alt1, _, skipped1 = sim.call(state)
    stall_steps = round(2.0 * sim.config.physics_rate)
    assert skipped1 - skipped0 > stall_steps // 2  # the missed steps were skipped, counted
    assert t1 - t0 < 1.5  # simulated time fell behind the wall clock: no catch-up
    # it fell as far as the simulated time allows (drag only slows it) in fixed steps h
    # (explicit Euler: g h^2 n (n + 1) / 2 over n steps)
    fallen, t, h = alt0 - alt1, t1 - t0, 1.0 / sim.config.physics_rate
    assert 0.0 < fallen <= vz0 * t + 0.5 * GRAVITY * t * (t + h) + 1e-6
