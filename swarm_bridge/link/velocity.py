"""The fix's velocity from the rate of its position, not from GLOBAL_POSITION_INT's vx, vy,
vz alone.

GLOBAL_POSITION_INT reports the position (``lat``, ``lon`` degE7, ``alt`` mm AMSL) and the
velocity (``vx``, ``vy``, ``vz`` cm/s, NED), and the two do not agree:

- The velocity is whole cm/s: vehicle-sim's ArduPilot vehicles creep vertically at
  3-4 mm/s, which reads 0, so a law that damps the velocity never sees the creep.
- PX4 sends the position from ``vehicle_global_position`` and the velocity from
  ``vehicle_local_position`` (``streams/GLOBAL_POSITION_INT.hpp``); on the PX4 v1.16 SIH the
  velocity differed from the rate of the position by a slowly varying 0.1-0.3 m/s
  vertically and up to 0.45 m/s horizontally, and a 3-D flock that held ``vz`` at 0 rose
  1-4 m a minute. The real ArduCopter SITL's lone hover moved 4.4 cm/s north and west
  with 2-3 cm/s reported.

The agent's position is the fix's, so the velocity it damps must be that position's rate.
:class:`FixVelocity` runs, on each NED axis, a second-order complementary filter that
estimates the bias of the reported velocity from the position: it integrates the reported
velocity minus the bias into a position estimate, and corrects estimate and bias by the
position's innovation with gains ``2 w`` and ``w^2`` (``w`` = 1 / ``time_constant``;
critically damped error dynamics ``s^2 + 2 w s + w^2``). Its output is the rate of that
estimate: the reported velocity minus the bias plus ``2 w`` times the innovation. That is
the position rate below ``w`` (a constant bias and the cm/s quantisation are gone in
steady state) and the reported velocity above it (no lag added to a manoeuvre), and it
integrates to the measured position's change within the estimate's offset from it. (The
reported velocity minus the bias alone would not: its error is the bias estimate's lag,
which integrates to 2 / w times the bias's change, +-0.4 m for the PX4 SIH's +-0.2 m/s
swings.) The filter needs only each fix's displacement from the one before (north
and east on the WGS-84 ellipsoid's meridian and prime-vertical radii, down the fall of
``alt``), so it keeps no reference point: its state is the estimate's offset from the last
measured position and the bias.

Resets: a fix more than :data:`MAX_GAP` s after the previous one, or whose position is
more than :data:`MAX_INNOVATION` m off the prediction on an axis (an estimator reset, a
position jump), restarts the position estimate at the measurement and keeps the bias; a
boot time more than :data:`REBOOT_BACK` s behind the last (a reboot) forgets the bias too.
A fix not newer than the last (a duplicate, or a reordered datagram within
:data:`REBOOT_BACK`) is skipped: the estimate stays. Non-finite input is rejected and
counted in :attr:`FixVelocity.rejected`.

Frames and units: displacements in m and velocities in m/s, NED (north, east, down, as
MAVLink's ``vx``, ``vy``, ``vz``); positions as GLOBAL_POSITION_INT in SI (deg, deg, m
AMSL); times in s of the autopilot's boot clock (``time_boot_ms`` / 1000).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_bridge.frames import WGS84_A, WGS84_B, GlobalFix, GlobalValues

TIME_CONSTANT = 1.0
"""s: 1 / w, the crossover: the bias settles in about 5 of it. The PX4 v1.16 SIH's bias
swings by +-0.2 m/s over about 30 s, which a 1 s constant follows to within 5 %."""
MAX_GAP = 0.5
"""s: a longer gap between fixes restarts the position estimate (w * gap stays below 0.83,
where the discrete filter is stable; fixes come at ``agent.stream_rate``, 20 Hz)."""
MAX_INNOVATION = 0.5
"""m: a position farther than this from the prediction restarts the position estimate (the
estimate's rate moves by 2 w times the innovation: a jump is not flown as a velocity)."""
MAX_BIAS = 1.0
"""m/s: the bias estimate is kept within this on each axis (a wild position cannot take
the velocity further from the reported one)."""
REBOOT_BACK = 1.0
"""s: a boot time this far behind the last is a reboot (as :mod:`.boot_clock`), nearer a
reordered fix."""
_E2 = 1.0 - (WGS84_B / WGS84_A) ** 2  # WGS-84 first eccentricity squared
_isfinite, _sin, _cos, _sqrt = math.isfinite, math.sin, math.cos, math.sqrt
_RADIANS = math.pi / 180.0  # (math.radians multiplies by the same double)


def displacement_ned(before: tuple[float, float, float],
                     after: tuple[float, float, float]) -> tuple[float, float, float]:
    """NED m from the geodetic point ``before`` (lat deg, lon deg, alt m) to ``after`` (a
    small step: the ellipsoid's meridian and prime-vertical radii at their mean latitude,
    plus their mean altitude)."""
    lat0, lon0, alt0 = before
    lat1, lon1, alt1 = after
    phi = (0.5 * (lat0 + lat1)) * _RADIANS
    height = 0.5 * (alt0 + alt1)
    s = _sin(phi)
    w2 = 1.0 - _E2 * s * s
    prime = WGS84_A / _sqrt(w2)
    meridian = prime * (1.0 - _E2) / w2
    dlon = (lon1 - lon0 + 180.0) % 360.0 - 180.0
    return ((meridian + height) * ((lat1 - lat0) * _RADIANS),
            (prime + height) * _cos(phi) * (dlon * _RADIANS), alt0 - alt1)


class FixVelocity:
    """The complementary filters of one autopilot's fixes (see the module docstring).

    Parameters
    ----------
    time_constant:
        s, 1 / w: the crossover between the position rate (slower) and the reported
        velocity (faster).
    max_gap, max_innovation, max_bias:
        s, m, m/s: see :data:`MAX_GAP`, :data:`MAX_INNOVATION`, :data:`MAX_BIAS`.
    """

    def __init__(self, time_constant: float = TIME_CONSTANT, max_gap: float = MAX_GAP,
                 max_innovation: float = MAX_INNOVATION, max_bias: float = MAX_BIAS) -> None:
        if not time_constant > 0.0 or not max_gap > 0.0 or max_gap / time_constant >= 0.83:
            raise ValueError(f"time_constant {time_constant!r} s and max_gap {max_gap!r} s: "
                             f"both > 0 and max_gap / time_constant < 0.83 (stability)")
        self.rate = 1.0 / float(time_constant)
        self.max_gap = float(max_gap)
        self.max_innovation = float(max_innovation)
        self.max_bias = float(max_bias)
        self.offset = [0.0, 0.0, 0.0]
        """NED m: the position estimate minus the last measured position."""
        self.bias = [0.0, 0.0, 0.0]
        """NED m/s: the estimated bias of the reported velocity (reported - true)."""
        self.time: float | None = None
        """s, boot clock: the time of the last fix used (None before the first)."""
        self._velocity = (0.0, 0.0, 0.0)  # NED m/s: the last estimate
        self._point: tuple[float, float, float] | None = None  # the last fix's lat, lon, alt
        self.resets = 0
        """Restarts of the position estimate (gaps, jumps, reboots; not the first fix)."""
        self.skipped = 0
        """Fixes not newer than the last, whose estimate was the one before."""
        self.rejected = 0
        """Fixes with a non-finite displacement, velocity or time."""

    @property
    def velocity(self) -> list[float]:
        """NED m/s: the last estimate."""
        return list(self._velocity)

    def update(self, point: tuple[float, float, float], reported: tuple[float, float, float],
               time: float) -> list[float] | None:
        """Take one fix: its geodetic ``point`` (lat deg, lon deg, alt m), its ``reported``
        velocity (NED m/s) and boot ``time`` s; return the estimated velocity (NED m/s), or
        None if the input is not finite (rejected, counted, the state kept)."""
        lat, lon, alt = point
        vn, ve, vd = reported
        velocity = self.estimate(lat, lon, alt, vn, ve, vd, time)
        return None if velocity is None else list(velocity)

    def estimate(self, lat: float, lon: float, alt: float, vn: float, ve: float, vd: float,
                 time: float) -> tuple[float, float, float] | None:
        """:meth:`update` in scalars (the link's path, once per fix): the point (deg, deg,
        m), the reported velocity (NED m/s), the boot time (s); the estimate (NED m/s) or
        None (rejected). Each axis is written out: the same operations as on three-lists,
        in a fifth of their time."""
        # one sum is not finite if any term is not; the full check tells an overflowing
        # sum of huge finite values from a NaN or an infinity
        if not _isfinite(lat + lon + alt + vn + ve + vd + time) and not (
                _isfinite(lat) and _isfinite(lon) and _isfinite(alt) and _isfinite(vn)
                and _isfinite(ve) and _isfinite(vd) and _isfinite(time)):
            self.rejected += 1
            return None
        last = self.time
        point = (lat, lon, alt)
        if last is not None and time <= last:
            if time >= last - REBOOT_BACK:
                self.skipped += 1
                return self._velocity
            self.bias = [0.0, 0.0, 0.0]
            self._restart()
        elif last is None or self._point is None:
            self.offset = [0.0, 0.0, 0.0]
        elif time - last > self.max_gap:
            self._restart()
        else:
            velocity = self._correct(displacement_ned(self._point, point), vn, ve, vd,
                                     time - last)
            if velocity is not None:
                self.time, self._point, self._velocity = time, point, velocity
                return velocity
        self.time, self._point = time, point
        bn, be, bd = self.bias
        velocity = self._velocity = (vn - bn, ve - be, vd - bd)
        return velocity

    def _correct(self, displacement: tuple[float, float, float], vn: float, ve: float,
                 vd: float, dt: float) -> tuple[float, float, float] | None:
        """Predict the position ``dt`` s on, correct estimate and bias by the innovation and
        return the estimate's rate over the step (NED m/s; ``vn``, ``ve``, ``vd`` the
        reported velocity); restart (and None) if an axis is off by more than
        ``max_innovation``."""
        dn, de, dd = displacement
        en, ee, ed = self.offset
        bn, be, bd = self.bias
        # the prediction's offset from the new measurement: old offset + estimated motion
        # - measured motion (= minus the innovation)
        an = en + (vn - bn) * dt - dn
        ae = ee + (ve - be) * dt - de
        ad = ed + (vd - bd) * dt - dd
        limit = self.max_innovation
        if abs(an) > limit or abs(ae) > limit or abs(ad) > limit:
            self._restart()
            return None
        rate = self.rate
        gain = 2.0 * rate
        # the estimate's rate (see the module docstring): innovation = -ahead
        velocity = (vn - bn - gain * an, ve - be - gain * ae, vd - bd - gain * ad)
        keep, learn, most = 1.0 - gain * dt, rate * rate * dt, self.max_bias
        self.offset = [keep * an, keep * ae, keep * ad]
        bn, be, bd = bn + learn * an, be + learn * ae, bd + learn * ad
        # each kept within +-most (as min(most, max(-most, b)), without the calls)
        self.bias = [most if bn > most else -most if bn < -most else bn,
                     most if be > most else -most if be < -most else be,
                     most if bd > most else -most if bd < -most else bd]
        return velocity

    def _restart(self) -> None:
        """Start the position estimate at the measurement (counted as a reset)."""
        self.resets += 1
        self.offset = [0.0, 0.0, 0.0]

    def fix(self, fix: GlobalFix) -> GlobalFix:
        """``fix`` with its velocity (``velocity_ned``, m/s NED) from the filters; ``fix``
        itself if they reject it."""
        vn, ve, vd = fix.velocity_ned.tolist()
        velocity = self.estimate(fix.lat, fix.lon, fix.alt, vn, ve, vd, fix.time_boot)
        if velocity is None:
            return fix
        return GlobalFix(fix.lat, fix.lon, fix.alt, fix.relative_alt, np.array(velocity),
                         fix.time_boot)

    def fix_of(self, values: GlobalValues) -> GlobalFix:
        """The fix of GLOBAL_POSITION_INT ``values`` (SI,
        :func:`~swarm_bridge.frames.global_position_values`) with its velocity from the
        filters (the reported one if they reject it): one fix built per message."""
        lat, lon, alt, relative, vn, ve, vd, boot = values
        velocity = self.estimate(lat, lon, alt, vn, ve, vd, boot)
        return GlobalFix(lat, lon, alt, relative,
                         np.array((vn, ve, vd) if velocity is None else velocity), boot)
