"""The vertical velocity from the altitude, not from GLOBAL_POSITION_INT.vz alone.

GLOBAL_POSITION_INT reports the altitude (``alt``, mm AMSL) and the velocity (``vz``, cm/s,
NED: positive down), and the two do not agree:

- ``vz`` is whole cm/s: vehicle-sim's ArduPilot vehicles creep vertically at 3-4 mm/s,
  which reads 0, so a law that damps the vertical velocity never sees the creep.
- PX4 sends ``alt`` from ``vehicle_global_position`` and ``vz`` from
  ``vehicle_local_position`` (``streams/GLOBAL_POSITION_INT.hpp``); on the PX4 v1.16 SIH
  ``vz`` differed from the rate of ``alt`` by a slowly varying 0.1-0.3 m/s, and a 3-D
  flock that held ``vz`` at 0 rose 1-4 m a minute.

The agent's position is ``alt``, so the velocity it damps must be the rate of ``alt``.
:class:`VerticalVelocity` is a second-order complementary filter that estimates the bias of
the reported velocity from the altitude: it integrates the reported up velocity minus the
bias into an altitude estimate, and corrects estimate and bias by the altitude's
innovation with gains ``2 w`` and ``w^2`` (``w`` = 1 / ``time_constant``; critically
damped error dynamics ``s^2 + 2 w s + w^2``). Its output, the reported velocity minus the
bias, is the altitude rate below ``w`` (a constant bias and the cm/s quantisation are
gone in steady state) and the reported velocity above it (no lag added to a manoeuvre).

Resets: a fix more than :data:`MAX_GAP` s after the previous one, or whose altitude is
more than :data:`MAX_INNOVATION` m off the prediction (an estimator reset), restarts the
altitude estimate at the measurement and keeps the bias; a boot time more than
:data:`REBOOT_BACK` s behind the last (a reboot) forgets the bias too. A fix not newer than
the last (a duplicate, or a reordered datagram within :data:`REBOOT_BACK`) is skipped:
the estimate stays. Non-finite input is rejected and counted in :attr:`rejected`.

Frames and units: altitudes in m, up (AMSL); velocities in m/s, NED down as MAVLink's
``vz`` (:meth:`VerticalVelocity.update` takes and returns the down velocity); times in s
of the autopilot's boot clock (``time_boot_ms`` / 1000).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_bridge.frames import GlobalFix

TIME_CONSTANT = 1.0
"""s: 1 / w, the crossover: the bias settles in about 5 of it. The PX4 v1.16 SIH's bias
swings by +-0.2 m/s over about 30 s, which a 1 s constant follows to within 5 %."""
MAX_GAP = 0.5
"""s: a longer gap between fixes restarts the altitude estimate (w * gap stays below 0.83,
where the discrete filter is stable; fixes come at ``agent.stream_rate``, 20 Hz)."""
MAX_INNOVATION = 1.0
"""m: an altitude farther than this from the prediction restarts the altitude estimate."""
MAX_BIAS = 1.0
"""m/s: the bias estimate is kept within this (a wild altitude cannot take the velocity
further from the reported one)."""
REBOOT_BACK = 1.0
"""s: a boot time this far behind the last is a reboot (as :mod:`.boot_clock`), nearer a
reordered fix."""


class VerticalVelocity:
    """The complementary filter of one autopilot's fixes (see the module docstring).

    Parameters
    ----------
    time_constant:
        s, 1 / w: the crossover between the altitude rate (slower) and the reported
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
        self.altitude: float | None = None
        """m, up: the altitude estimate (None before the first fix and after a reset)."""
        self.bias = 0.0
        """m/s, up: the estimated bias of the reported velocity (reported - true)."""
        self.time: float | None = None
        """s, boot clock: the time of the last fix used."""
        self.down = 0.0
        """m/s, NED down: the last estimate."""
        self.resets = 0
        """Restarts of the altitude estimate (gaps, jumps, reboots; not the first fix)."""
        self.skipped = 0
        """Fixes not newer than the last, whose estimate was the one before."""
        self.rejected = 0
        """Fixes with a non-finite altitude, velocity or time."""

    def update(self, altitude: float, down: float, time: float) -> float | None:
        """Take one fix: ``altitude`` m up, reported ``down`` velocity m/s NED, boot
        ``time`` s; return the estimated down velocity (m/s NED), or None if the input is
        not finite (rejected, counted, the state kept)."""
        if not (math.isfinite(altitude) and math.isfinite(down) and math.isfinite(time)):
            self.rejected += 1
            return None
        up = -down
        last = self.time
        if last is not None and time <= last:
            if time >= last - REBOOT_BACK:
                self.skipped += 1
                return self.down
            self.bias = 0.0
            self._restart(altitude, time)
        elif self.altitude is None or last is None or time - last > self.max_gap:
            self._restart(altitude, time)
        else:
            dt = time - last
            predicted = self.altitude + (up - self.bias) * dt
            innovation = altitude - predicted
            if abs(innovation) > self.max_innovation:
                self._restart(altitude, time)
            else:
                self.altitude = predicted + 2.0 * self.rate * dt * innovation
                bias = self.bias - self.rate * self.rate * dt * innovation
                self.bias = min(self.max_bias, max(-self.max_bias, bias))
                self.time = time
        self.down = -(up - self.bias)
        return self.down

    def _restart(self, altitude: float, time: float) -> None:
        """Start the altitude estimate at the measurement (a reset after the first)."""
        if self.altitude is not None:
            self.resets += 1
        self.altitude = altitude
        self.time = time

    def fix(self, fix: GlobalFix) -> GlobalFix:
        """``fix`` with its down velocity from the filter (the altitude ``fix.alt`` m AMSL,
        the reported ``fix.velocity_ned[2]``, ``fix.time_boot``); the horizontal velocity
        as reported. ``fix`` itself if the filter rejects it."""
        reported = fix.velocity_ned
        down = self.update(fix.alt, float(reported[2]), fix.time_boot)
        if down is None:
            return fix
        return GlobalFix(lat=fix.lat, lon=fix.lon, alt=fix.alt, relative_alt=fix.relative_alt,
                         velocity_ned=np.array((reported[0], reported[1], down)),
                         time_boot=fix.time_boot)
