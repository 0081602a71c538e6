"""A 3-D point-mass multirotor, integrated at a fixed step.

Frame: local NED (x north, y east, z down), metres, relative to the vehicle's home
(the ground is z = 0). The flight controller gives an acceleration command; the airframe
reaches it through a first-order lag (time constant ``tau``, s) after the tilt and
vertical-thrust limits; air drag pulls the velocity toward the wind; the ground stops
descent. Everything is plain floats: a step costs a few microseconds.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

GRAVITY = 9.80665  # m/s^2


def clamp(x: float, lo: float, hi: float) -> float:
    """``x`` limited to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


def limit_norm2(x: float, y: float, limit: float) -> tuple[float, float]:
    """(x, y) scaled down to norm ``limit`` when it is longer."""
    n = math.hypot(x, y)
    if n > limit > 0.0:
        s = limit / n
        return x * s, y * s
    return x, y


class Limits:
    """Physical limits: ``tilt`` (rad), ``climb_accel`` (m/s^2 up), ``speed`` (m/s).

    ``horizontal_accel`` (m/s^2), the largest horizontal acceleration the tilt limit allows,
    is kept with ``tilt`` (the physics step reads it every step)."""

    __slots__ = ("_tilt", "climb_accel", "horizontal_accel", "speed")

    def __init__(self, tilt: float = math.radians(30.0), climb_accel: float = 6.0,
                 speed: float = 25.0) -> None:
        self.tilt = tilt
        self.climb_accel = climb_accel
        self.speed = speed

    @property
    def tilt(self) -> float:
        """Largest lean angle, rad."""
        return self._tilt

    @tilt.setter
    def tilt(self, value: float) -> None:
        self._tilt = value
        self.horizontal_accel = GRAVITY * math.tan(value)

    def __repr__(self) -> str:
        return (f"Limits(tilt={self._tilt!r}, climb_accel={self.climb_accel!r}, "
                f"speed={self.speed!r})")


@dataclass
class Wind:
    """Seeded wind: mean ``speed`` (m/s) from ``direction`` (deg, where it blows from),
    plus first-order Gauss-Markov gusts of standard deviation ``gust`` (m/s) and
    correlation time ``tau`` (s). ``velocity`` is the current wind (NED, m/s)."""

    speed: float = 0.0
    direction: float = 0.0
    gust: float = 0.0
    tau: float = 5.0
    rng: random.Random = field(default_factory=random.Random)
    _gn: float = 0.0
    _ge: float = 0.0
    _mean: tuple[float, float, float, float] = field(  # speed, direction, north, east
        default=(0.0, 0.0, 0.0, 0.0), init=False, repr=False, compare=False)

    @property
    def velocity(self) -> tuple[float, float]:
        """(north, east) wind velocity, m/s, NED."""
        speed, direction, n, e = self._mean
        if speed != self.speed or direction != self.direction:
            d = math.radians(self.direction)
            n, e = -self.speed * math.cos(d), -self.speed * math.sin(d)
            self._mean = (self.speed, self.direction, n, e)
        return (n + self._gn, e + self._ge)

    def step(self, dt: float) -> None:
        """Advance the gust process by ``dt`` seconds."""
        if self.gust <= 0.0:
            return
        a = math.exp(-dt / self.tau)
        s = self.gust * math.sqrt(1.0 - a * a)
        self._gn = a * self._gn + s * self.rng.gauss(0.0, 1.0)
        self._ge = a * self._ge + s * self.rng.gauss(0.0, 1.0)


@dataclass
class Battery:
    """A 4S pack: ``capacity`` (mAh), state of charge ``soc`` in [0, 1], draw in A."""

    capacity: float = 5000.0
    cells: int = 4
    soc: float = 1.0
    current: float = 0.0
    consumed_mah: float = 0.0

    @property
    def voltage(self) -> float:
        """Pack voltage (V) from a linear cell curve 3.5 V (empty) .. 4.2 V (full)."""
        return self.cells * (3.5 + 0.7 * self.soc) - 0.01 * self.current

    def step(self, dt: float, current: float) -> None:
        """Drain ``current`` amps for ``dt`` seconds."""
        self.current = current
        used = current * dt / 3.6  # mAh
        self.consumed_mah += used
        capacity = self.capacity
        soc = self.soc - used / (capacity if capacity > 1.0 else 1.0)
        self.soc = soc if soc > 0.0 else 0.0


class PointMass:
    """State and integration of one airframe (NED, SI).

    ``pos``/``vel``/``acc`` are lists [n, e, d]; ``acc`` is the achieved acceleration
    excluding drag and gravity compensation. ``on_ground`` is true while resting on z = 0.
    """

    __slots__ = ("acc", "drag", "limits", "on_ground", "pos", "tau", "vel", "yaw", "yaw_rate")

    def __init__(self, limits: Limits, tau: float = 0.15, drag: float = 0.25) -> None:
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.limits = limits
        self.tau = tau
        self.drag = drag
        self.on_ground = True

    def step(self, dt: float, cmd: tuple[float, float, float], thrust_on: bool,
             wind: tuple[float, float] = (0.0, 0.0)) -> None:
        """Advance by ``dt`` s under acceleration command ``cmd`` (NED, m/s^2).

        ``thrust_on`` false (disarmed) means no thrust: the vehicle falls or rests.
        """
        lim = self.limits
        acc = self.acc
        if thrust_on:
            ax, ay, az = cmd
            n = math.hypot(ax, ay)
            limit = lim.horizontal_accel
            if n > limit > 0.0:
                s = limit / n
                ax, ay = ax * s, ay * s
            lo = -lim.climb_accel
            az = lo if az < lo else GRAVITY if az > GRAVITY else az
            tau = self.tau
            k = dt / (dt if dt > tau else tau)
            acc[0] += (ax - acc[0]) * k
            acc[1] += (ay - acc[1]) * k
            acc[2] += (az - acc[2]) * k
        else:
            acc[0] += -acc[0]
            acc[1] += -acc[1]
            acc[2] += GRAVITY - acc[2]
        vel = self.vel
        pos = self.pos
        if self.on_ground and acc[2] >= 0.0:
            # resting: no lift, so ground friction holds it where it is
            vel[0] = vel[1] = vel[2] = 0.0
            acc[0] = acc[1] = 0.0
            acc[2] = 0.0  # the ground carries the weight: a climb command lifts at once
            self.yaw = (self.yaw + self.yaw_rate * dt + math.pi) % (2.0 * math.pi) - math.pi
            return
        airborne = thrust_on and not self.on_ground
        drag = self.drag if (airborne or pos[2] < -0.05) else 0.0
        vx = vel[0] + (acc[0] + drag * (wind[0] - vel[0])) * dt
        vy = vel[1] + (acc[1] + drag * (wind[1] - vel[1])) * dt
        vz = vel[2] + (acc[2] - drag * vel[2]) * dt
        speed = lim.speed
        vh = math.hypot(vx, vy)
        if vh > speed:
            s = speed / vh
            vx *= s
            vy *= s
        vz = -speed if vz < -speed else speed * 2.0 if vz > speed * 2.0 else vz
        vel[0], vel[1], vel[2] = vx, vy, vz
        pos[0] += vx * dt
        pos[1] += vy * dt
        z = pos[2] = pos[2] + vz * dt
        if z >= 0.0 and vz >= 0.0:
            # ground contact: no penetration, friction stops horizontal motion
            pos[2] = 0.0
            vel[0] = vel[1] = vel[2] = 0.0
            acc[0] = acc[1] = 0.0
            acc[2] = min(acc[2], 0.0)
            self.on_ground = True
        elif z < -0.01 or vz < 0.0:
            self.on_ground = False
        self.yaw = (self.yaw + self.yaw_rate * dt + math.pi) % (2.0 * math.pi) - math.pi

    def attitude(self) -> tuple[float, float]:
        """(roll, pitch) in rad that produce the current horizontal acceleration at ``yaw``."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        fwd = c * self.acc[0] + s * self.acc[1]
        right = -s * self.acc[0] + c * self.acc[1]
        thrust = max(GRAVITY - self.acc[2], 0.1)
        return math.atan2(right, thrust), -math.atan2(fwd, thrust)


def sqrt_controller(error: float, kp: float, accel: float) -> float:
    """ArduPilot-style square-root controller: a velocity demand from a position error
    (m -> m/s) that is linear (gain ``kp``) near zero and decelerates at ``accel`` far out."""
    if accel <= 0.0 or kp <= 0.0:
        return kp * error
    linear = accel / (kp * kp)
    e = abs(error)
    if e <= linear:
        return kp * error
    return math.copysign(math.sqrt(2.0 * accel * (e - 0.5 * linear)), error)


def pos_vel_control(pos: Sequence[float], vel: Sequence[float],
                    p_t: tuple[float, float, float] | None,
                    v_t: tuple[float, float, float],
                    a_ff: tuple[float, float, float],
                    v_max_xy: float, v_up: float, v_dn: float,
                    kp_xy: float = 1.0, kv_xy: float = 2.5,
                    kp_z: float = 2.0, kv_z: float = 4.0,
                    accel_xy: float = 2.5, accel_z: float = 2.5) -> tuple[float, float, float]:
    """Cascaded position / velocity controller, NED SI.

    The position error gives a velocity demand through :func:`sqrt_controller` (added to
    ``v_t``), limited to ``v_max_xy`` horizontally and ``v_up``/``v_dn`` vertically; the
    velocity error times ``kv`` gives an acceleration added to ``a_ff``. ``p_t`` None
    means velocity control only.
    """
    vx, vy, vz = v_t
    if p_t is not None:
        ex, ey = p_t[0] - pos[0], p_t[1] - pos[1]
        eh = math.hypot(ex, ey)
        if eh > 1e-9:
            vh = sqrt_controller(eh, kp_xy, accel_xy)
            vx += vh * ex / eh
            vy += vh * ey / eh
        vz += sqrt_controller(p_t[2] - pos[2], kp_z, accel_z)
    n = math.hypot(vx, vy)
    if n > v_max_xy > 0.0:
        s = v_max_xy / n
        vx, vy = vx * s, vy * s
    lo = -v_up
    vz = lo if vz < lo else v_dn if vz > v_dn else vz
    return (a_ff[0] + kv_xy * (vx - vel[0]),
            a_ff[1] + kv_xy * (vy - vel[1]),
            a_ff[2] + kv_z * (vz - vel[2]))


@dataclass
class GpsNoise:
    """Slowly varying position error (Gauss-Markov), ``sigma`` m horizontal (1.5x vertical)."""

    sigma: float = 0.0
    tau: float = 20.0
    rng: random.Random = field(default_factory=random.Random)
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def step(self, dt: float) -> None:
        """Advance the error process by ``dt`` seconds."""
        if self.sigma <= 0.0:
            return
        a = math.exp(-dt / self.tau)
        s = math.sqrt(1.0 - a * a)
        for i, scale in enumerate((1.0, 1.0, 1.5)):
            self.offset[i] = a * self.offset[i] + s * self.sigma * scale * self.rng.gauss(0.0, 1.0)
