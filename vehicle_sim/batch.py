"""The steady flight of many vehicles as numpy arrays: one physics step for all of them.

A vehicle flying on external setpoints - ArduPilot GUIDED (the agent's acceleration form
with GUID_OPTIONS "no velocity XY", or a velocity, position or position+velocity target),
PX4 OFFBOARD after its take-off ramp (position, position+velocity, velocity, open-loop
acceleration) - does the same arithmetic every step: the controller, the input shaping,
the point mass, the yaw loop, the battery. :class:`SteadyFlight` holds that state for all
of a fleet's vehicles as the columns of two arrays (row ``k`` = vehicle ``k``) and advances
every steady vehicle with one set of numpy operations per step, the same operations in the
same order as :meth:`Vehicle.step` (NED, SI; property-tested against it).

Anything unusual runs the vehicle's own step: on the ground, near the ground, taking off or
landing, another mode or target kind, a failsafe, a setpoint timeout, wind gusts or GPS
noise, a gain or step different from the batch's. Such a vehicle leaves the arrays at the
step where its own path would branch (the link timeouts and GUID_TIMEOUT are checked for
all rows at once before each step) and is taken back once its own step leaves it steady.

While a vehicle is in the arrays its objects (``pm``, ``battery``, ``target``, ...) are
written from them only when something reads them: its high-rate telemetry is packed from
the arrays for all rows at once (:attr:`SteadyFlight.telemetry`,
:mod:`vehicle_sim.batch_telemetry`); :meth:`refresh` before the vehicle's other encoders
run, every :data:`REFRESH_STEPS` steps for readers in other threads, before a
heartbeat or setpoint is handled (:meth:`before_datagram`: the vehicle stays, the part of
its state a handler reads is written, the rest when read, and its message inputs are
gathered again before the next step), and :meth:`release` (written back, out of the
arrays) before any other datagram, a reboot or a direct step;
:class:`~vehicle_sim.fleet.Fleet` releases all of them around ``call``. Python has no
``sendmmsg``: the telemetry still goes out one ``sendto`` per frame and peer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from vehicle_sim.batch_telemetry import ArrayTelemetry, TelemetryRows
from vehicle_sim.physics import GRAVITY
from vehicle_sim.vehicle.control import INTEGRAL_MAX_XY, YAW_GAIN, YAW_RATE_CMD_MAX, Gains
from vehicle_sim.vehicle.core import CURRENT_HOVER, CURRENT_PER_ACCEL
from vehicle_sim.vehicle.flight_modes import GUID_OPTION_NO_VEL_XY, Guided, Offboard
from vehicle_sim.vehicle.state import ACCELERATION, POSITION, POSITION_VELOCITY, VELOCITY
from vehicle_sim.vehicle.takeoff_ramp import TakeoffState

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

REFRESH_STEPS = 25
"""Steps between two write-backs of every vehicle in the arrays (readers elsewhere)."""
GROUND_MARGIN = 0.05
"""m: a steady vehicle stays this far above the reach of one step's descent (so that its
step never touches the ground, whose contact is the vehicle's own path)."""

# kinds of steady rows
_OUT, _AP_ACCEL, _OPEN_ACCEL, _CONTROL = 0.0, 1.0, 2.0, 3.0

# state rows (written back): position, velocity, achieved acceleration (NED), yaw, yaw rate,
# simulated time, shaped input acceleration and when it was shaped, velocity integral,
# battery, the integrated acceleration target's position and velocity, the command, the yaw
# target (rad)
(PX, PY, PZ, VX, VY, VZ, AX, AY, AZ, YAW, YAWR, ST, SX, SY, SHAT, IX, IY, IZ, SOC, CUR, MAH,
 TPX, TPY, TPZ, TVX, TVY, TVZ, CX, CY, CZ, YT) = range(31)
_STATE_ROWS = 31
# input rows (gathered with the state): the controller's position, velocity and
# feed-forward, the acceleration target, kind and whether the control has a position,
# time-outs, the target's yaw (NaN: none, the yaw target stays) and yaw rate - the rows a
# heartbeat or setpoint can change, first - then limits, wind, GPS offset, yaw slew
(CPX, CPY, CPZ, CVX, CVY, CVZ, CAX, CAY, CAZ, TAX, TAY, TAZ, KIND, HASPOS, STAMP, GTO, SPL,
 OFL, HBL, HBT, YTGT, YRC, RATEMODE, VXY, VUP, VDN, HACC, CLIMB, SPEED, TAUK, DRAG, SHK, JERK,
 WN, WE, WZ, OFX, OFY, OFZ, SLEW, FLOOR, CAP) = range(42)
_INPUT_ROWS = 42
_MESSAGE_ROWS = RATEMODE + 1
"""The input rows (``u[:_MESSAGE_ROWS]``) that follow from what a heartbeat or setpoint
handler changes (the target, the link clocks); a vehicle's other inputs (parameters,
limits, wind, GPS offset, yaw slew) change only through other messages and entry points,
which take it out of the arrays."""

_INF = math.inf
_NAN = math.nan
_ZERO = (0.0, 0.0, 0.0)
_TWO_PI = 2.0 * math.pi


def _clamp(x: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
    """``lo if x < lo else hi if x > hi else x``, elementwise."""
    return np.where(x < lo, lo, np.where(x > hi, hi, x))


def _sqrt_controller(error: np.ndarray, kp: float, accel: float) -> np.ndarray:
    """:func:`vehicle_sim.physics.sqrt_controller` for an array of errors (scalar gains)."""
    if accel <= 0.0 or kp <= 0.0:
        return kp * error
    linear = accel / (kp * kp)
    e = np.abs(error)
    near = e <= linear
    if near.all():
        return kp * error  # (the usual case near a target: the square root's branch unused)
    far = np.copysign(np.sqrt(np.maximum(2.0 * accel * (e - 0.5 * linear), 0.0)), error)
    return np.where(near, kp * error, far)


def _limit_norm(x: np.ndarray, y: np.ndarray, limit: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`vehicle_sim.physics.limit_norm2` elementwise."""
    n = np.hypot(x, y)
    over = (n > limit) & (limit > 0.0)
    if not over.any():
        return x, y  # (the usual case: no row at its limit)
    s = limit / np.where(over, n, 1.0)
    return np.where(over, x * s, x), np.where(over, y * s, y)


MIN_VEHICLES = 12
"""A fleet smaller than this steps every vehicle by its own step: the arrays' step has a
fixed cost of about 60-100 µs, and a vehicle's own steady step costs about 9 µs."""


class SteadyFlight:
    """The steady vehicles of a fleet (``vehicles``, one clock and step ``dt`` s) as arrays.

    :meth:`step` runs one physics step of every vehicle: the steady ones here, the others
    through :meth:`Vehicle.step`; a vehicle outside is taken in at the start of a step
    when its state allows, in a fleet of at least ``min_vehicles``.
    """

    def __init__(self, vehicles: Sequence[Vehicle], dt: float,
                 min_vehicles: int = MIN_VEHICLES) -> None:
        self.vehicles = list(vehicles)
        self.dt = dt
        n = len(self.vehicles)
        self.enabled = n >= min_vehicles
        """Vehicles are taken into the arrays (the fleet is large enough)."""
        self.clock: Callable[[], float] | None = self.vehicles[0].clock if n else None
        self.x = np.zeros((_STATE_ROWS, n))
        self.u = np.zeros((_INPUT_ROWS, n))
        self.u[KIND] = _OUT
        self.u[CAP] = 1.0  # rows never taken in are computed too: no division by zero
        self.active = np.zeros(n, dtype=bool)
        self.gains: Gains | None = None
        self.steps = 0
        self.array_steps = 0  # vehicle-steps flown in the arrays
        self.own_steps = 0  # vehicle-steps flown by Vehicle.step
        self.drops = 0  # times a vehicle left the arrays
        self._outside: list[int] = list(range(n))
        self._kinds = [0, 0, 0, 0]  # rows in the arrays by kind
        self._stale: set[int] = set()  # rows whose inputs a message may have changed (their
        # motion written before it, the rest of their state when read: _settle)
        self._written = [-1] * n  # the step after which each row was last written back
        x, u = self.x, self.u
        self.telemetry = ArrayTelemetry(
            [v.home for v in self.vehicles],
            TelemetryRows(pos=(x[PX], x[PY], x[PZ]), gps_offset=(u[OFX], u[OFY], u[OFZ]),
                          vel=(x[VX], x[VY], x[VZ]), acc=(x[AX], x[AY], x[AZ]), yaw=x[YAW],
                          yaw_rate=x[YAWR]))
        """The high-rate telemetry payloads of every row, packed at once per step."""
        for k, v in enumerate(self.vehicles):
            v.batch = None
            v.batch_row = k

    @property
    def count(self) -> int:
        """Vehicles whose flight state the arrays hold now."""
        k = self._kinds
        return k[1] + k[2] + k[3]

    # ---------------------------------------------------------------- admission
    def steady_kind(self, v: Vehicle) -> float:
        """The row kind ``v`` would fly in the arrays now, ``_OUT`` (0) when it cannot."""
        pm = v.pm
        if not v.armed or v.landed or pm.on_ground or not v.boot_state.done:
            return _OUT
        if v.clock is not self.clock or v.dt != self.dt or v.wind.gust > 0.0 \
                or v.gps.sigma > 0.0 or v.reboot_due is not None:
            return _OUT
        fs = v.failsafes
        if fs.gcs_failsafe or fs.offboard_failsafe:
            return _OUT
        if pm.pos[2] > -(2.0 * pm.limits.speed * self.dt + GROUND_MARGIN):
            return _OUT
        gains = v.control.gains
        if self.gains is not None and gains != self.gains:
            return _OUT
        return self._target_kind(v)

    @staticmethod
    def _target_kind(v: Vehicle) -> float:
        """:meth:`steady_kind` of ``v`` (in the air, no failsafe, the batch's gains) by its
        mode and target: the part of it a heartbeat or setpoint can change."""
        gains = v.control.gains
        mode = v.flight_mode
        t = v.target
        kind = t.kind
        if type(mode) is Guided:
            if kind == ACCELERATION:
                if t.pos is None or not int(v.params["GUID_OPTIONS"]) & GUID_OPTION_NO_VEL_XY \
                        or gains.ki_xy > 0.0 or gains.ki_z > 0.0:
                    return _OUT
                return _AP_ACCEL
            if kind == VELOCITY or (kind in (POSITION, POSITION_VELOCITY) and t.pos is not None):
                return _CONTROL
            return _OUT
        if type(mode) is Offboard:
            if v.control.takeoff_ramp.state is not TakeoffState.FLIGHT:
                return _OUT
            if kind == ACCELERATION:
                return _OPEN_ACCEL
            if kind == VELOCITY or (kind in (POSITION, POSITION_VELOCITY) and t.pos is not None):
                return _CONTROL
        return _OUT

    def _state(self, v: Vehicle, kind: float) -> tuple[float, ...]:
        """Vehicle ``v``'s state column as a row of ``kind``; sets what its next step in
        the air would set first (land detector, shaping restart)."""
        if self.gains is None:
            self.gains = v.control.gains
        pm = v.pm
        ctl = v.control
        b = v.battery
        t = v.target
        dt = self.dt
        p, vel, acc = pm.pos, pm.vel, pm.acc
        v.land_detector.ground_time = 0.0
        v.land_detector.was_airborne = True
        tp = t.pos if kind == _AP_ACCEL and t.pos is not None else _ZERO
        tv = t.vel if kind == _AP_ACCEL else _ZERO
        s = ctl.shaped
        if kind != _CONTROL and v.sim_time + dt - ctl._shaped_at > 1.5 * dt:
            s[0], s[1] = acc[0], acc[1]  # what shape_accel restarts from
        i = ctl.integral
        state = (p[0], p[1], p[2], vel[0], vel[1], vel[2], acc[0], acc[1], acc[2],
                 pm.yaw, pm.yaw_rate, v.sim_time, s[0], s[1], ctl._shaped_at,
                 i[0], i[1], i[2], b.soc, b.current, b.consumed_mah,
                 tp[0], tp[1], tp[2], tv[0], tv[1], tv[2], *v.cmd_acc, v.yaw_target)
        return state

    def _inputs(self, v: Vehicle, kind: float) -> tuple[float, ...]:
        """Vehicle ``v``'s input columns as a row of ``kind``."""
        pm = v.pm
        ctl = v.control
        lim = pm.limits
        dt = self.dt
        vxy, vup, vdn = ctl.speeds()
        tau = pm.tau
        b = v.battery
        wn, we = v.wind.velocity
        off = v.gps.offset
        return (
            *self._message_inputs(v, kind), vxy, vup, vdn, lim.horizontal_accel,
            lim.climb_accel, lim.speed,
            dt / (dt if dt > tau else tau), pm.drag, dt / max(ctl.input_tc, dt),
            ctl.input_jerk * dt if ctl.input_jerk > 0.0 else 0.0,
            wn, we, 0.0, off[0], off[1], off[2], ctl.yaw_slew,
            -(2.0 * lim.speed * dt + GROUND_MARGIN), b.capacity if b.capacity > 1.0 else 1.0)

    def _message_inputs(self, v: Vehicle, kind: float) -> tuple[float, ...]:
        """Vehicle ``v``'s input columns of the :data:`_MESSAGE_ROWS` as a row of ``kind``."""
        t = v.target
        mode = v.flight_mode
        guided = type(mode) is Guided
        if guided and t.kind == POSITION:
            cv, ca = _ZERO, _ZERO  # ArduPilot flies a position target alone
        else:
            cv, ca = t.vel, t.acc
        has_pos = kind == _AP_ACCEL or (kind == _CONTROL and t.kind != VELOCITY)
        cp = t.pos if has_pos and t.pos is not None else _ZERO
        guid_to = v.params["GUID_TIMEOUT"] if guided and t.kind != POSITION else _INF
        fs = v.failsafes
        of_loss = v.params["COM_OF_LOSS_T"] if mode.needs_offboard_signal else _INF
        act, hb_timeout = v.gcs_failsafe_setting
        if fs.gcs_last_hb < 0 or act == 0:
            hb_timeout = _INF
        rate_mode = t.yaw_rate is not None and t.yaw is None  # (both modes follow the target)
        yrc = (-YAW_RATE_CMD_MAX if t.yaw_rate < -YAW_RATE_CMD_MAX else YAW_RATE_CMD_MAX
               if t.yaw_rate > YAW_RATE_CMD_MAX else t.yaw_rate) if rate_mode else 0.0
        return (cp[0], cp[1], cp[2], cv[0], cv[1], cv[2], ca[0], ca[1], ca[2],
                t.acc[0], t.acc[1], t.acc[2], kind, 1.0 if has_pos else 0.0, t.stamp,
                guid_to, v.sp_last, of_loss, fs.gcs_last_hb, hb_timeout,
                _NAN if t.yaw is None else t.yaw, yrc, 1.0 if rate_mode else 0.0)

    def _expired(self, v: Vehicle, inputs: tuple[float, ...]) -> bool:
        """A time-out of the row's ``inputs`` has run out (offboard signal, GCS heartbeat,
        GUID_TIMEOUT): :meth:`step` would release the row before its first step."""
        now = self.clock()  # type: ignore[misc]
        return (now - inputs[SPL] > inputs[OFL] or now - inputs[HBL] > inputs[HBT]
                or v.sim_time + self.dt - inputs[STAMP] > inputs[GTO])

    def _admit(self, pending: list[int]) -> list[int]:
        """Take in every vehicle of rows ``pending`` that is steady; the rows left out."""
        vehicles = self.vehicles
        rows: list[int] = []
        states: list[tuple[float, ...]] = []
        inputs: list[tuple[float, ...]] = []
        out: list[int] = []
        kinds = self._kinds
        for k in pending:
            v = vehicles[k]
            if v.batch is not None:
                continue  # listed twice
            kind = self.steady_kind(v)
            if kind == _OUT:
                out.append(k)
                continue
            inp = self._inputs(v, kind)
            if self._expired(v, inp):
                out.append(k)  # its own step fails over or stops first
                continue
            state = self._state(v, kind)
            rows.append(k)
            states.append(state)
            inputs.append(inp)
            kinds[int(kind)] += 1
            v.batch = self
        if len(rows) == 1:
            k = rows[0]
            self.x[:, k] = states[0]
            self.u[:, k] = inputs[0]
            self.active[k] = True
        elif rows:
            self.x[:, rows] = np.array(states).T
            self.u[:, rows] = np.array(inputs).T
            self.active[rows] = True
        return out

    def _regather(self) -> None:
        """The stale rows' message inputs gathered again (a row goes stale only through a
        heartbeat or setpoint: :meth:`before_datagram`); a row whose kind changed is
        dropped (and taken in again whole by the admission that follows)."""
        vehicles = self.vehicles
        u = self.u
        rows: list[int] = []
        inputs: list[tuple[float, ...]] = []
        kinds = u[KIND].tolist()
        target_kind = self._target_kind
        message_inputs = self._message_inputs
        for k in sorted(self._stale):
            v = vehicles[k]
            kind = target_kind(v)
            if kind != kinds[k]:
                self._settle(v, k)  # its objects hold its state (no step since the message)
                self._drop(v, k)
                continue
            rows.append(k)
            inputs.append(message_inputs(v, kind))
        self._stale.clear()
        if len(rows) == 1:
            u[:_MESSAGE_ROWS, rows[0]] = inputs[0]
        elif rows:
            u[:_MESSAGE_ROWS, rows] = np.array(inputs).T

    # ---------------------------------------------------------------- write-back
    def _write_back(self, v: Vehicle, xs: list[float]) -> None:
        self._written[v.batch_row] = self.steps
        self._write_motion(v, xs)
        self._write_rest(v, xs)

    @staticmethod
    def _write_motion(v: Vehicle, xs: list[float]) -> None:
        """The state a heartbeat or setpoint handler reads (position, velocity, yaw, the
        simulated time; ArduPilot's integrated acceleration target, whose lists a new
        acceleration target keeps): written before one runs (:meth:`before_datagram`)."""
        pm = v.pm
        pm.pos[0], pm.pos[1], pm.pos[2] = xs[PX], xs[PY], xs[PZ]
        pm.vel[0], pm.vel[1], pm.vel[2] = xs[VX], xs[VY], xs[VZ]
        pm.yaw = xs[YAW]
        v.sim_time = xs[ST]
        t = v.target
        if t.kind == ACCELERATION and type(v.flight_mode) is Guided:
            t.pos[0], t.pos[1], t.pos[2] = xs[TPX], xs[TPY], xs[TPZ]  # type: ignore[index]
            t.vel[0], t.vel[1], t.vel[2] = xs[TVX], xs[TVY], xs[TVZ]

    @staticmethod
    def _write_rest(v: Vehicle, xs: list[float]) -> None:
        """The state no heartbeat or setpoint handler reads or changes: written when read
        (the target, which one may replace, is not written here)."""
        pm = v.pm
        pm.acc[0], pm.acc[1], pm.acc[2] = xs[AX], xs[AY], xs[AZ]
        pm.yaw_rate = xs[YAWR]
        v.cmd_acc = (xs[CX], xs[CY], xs[CZ])
        v.yaw_target = xs[YT]
        ctl = v.control
        ctl.shaped[0], ctl.shaped[1] = xs[SX], xs[SY]
        ctl._shaped_at = xs[SHAT]
        i = ctl.integral
        i[0], i[1], i[2] = xs[IX], xs[IY], xs[IZ]
        b = v.battery
        b.soc, b.current, b.consumed_mah = xs[SOC], xs[CUR], xs[MAH]

    def _settle(self, v: Vehicle, k: int, xs: list[float] | None = None) -> None:
        """Write what ``v``'s objects lack of row ``k``'s state (``xs``: the row as a list):
        nothing after a full write-back since the last step; for a stale row (its motion
        written before its message, which may have changed the target) the rest; else
        all of it."""
        if self._written[k] == self.steps:
            return
        if xs is None:
            xs = self.x[:, k].tolist()
        if k in self._stale:
            self._written[k] = self.steps
            self._write_rest(v, xs)
        else:
            self._write_back(v, xs)

    def refresh(self, v: Vehicle) -> None:
        """Write ``v``'s state from the arrays into its objects (it stays in them)."""
        self._settle(v, v.batch_row)

    def before_datagram(self, v: Vehicle, input_frame: bool) -> None:
        """A datagram for ``v`` is about to be handled: one frame (signed or not) of a
        message whose handler changes only inputs (``input_frame``:
        :func:`~vehicle_sim.vehicle.fast_decode.is_input_frame`; the target, the link
        clocks) leaves ``v`` in the arrays, what its handler reads written
        (:meth:`_write_motion`) and its inputs gathered again before the next step;
        anything else releases it."""
        k = v.batch_row
        if input_frame:
            if k not in self._stale:
                if self._written[k] != self.steps:
                    self._write_motion(v, self.x[:, k].tolist())
                self._stale.add(k)
        else:
            self.release(v)

    def _drop(self, v: Vehicle, k: int) -> None:
        self.drops += 1
        self._stale.discard(k)
        self.active[k] = False
        self._kinds[int(self.u[KIND, k])] -= 1
        self.u[KIND, k] = _OUT
        v.batch = None
        self._outside.append(k)

    def release(self, v: Vehicle) -> None:
        """Write ``v``'s state back and take it out of the arrays: its own objects are its
        state again (until a step takes it back)."""
        k = v.batch_row
        self._settle(v, k)
        self._drop(v, k)

    def release_all(self) -> None:
        """:meth:`release` every vehicle in the arrays."""
        if not self.count:
            return
        rows = self.x.T.tolist()
        for v in self.vehicles:
            if v.batch is self:
                k = v.batch_row
                self._settle(v, k, rows[k])
                self._drop(v, k)

    def refresh_all(self) -> None:
        """:meth:`refresh` every vehicle in the arrays."""
        rows = self.x.T.tolist()
        settle = self._settle
        for v in self.vehicles:
            if v.batch is self:
                k = v.batch_row
                settle(v, k, rows[k])

    # ---------------------------------------------------------------- the step
    def step(self) -> None:
        """One physics step of ``dt`` s of every vehicle."""
        vehicles = self.vehicles
        own: list[int] = []
        if self._stale:
            self._regather()
        if not self.enabled:
            for v in vehicles:
                v.step()
            self.own_steps += len(vehicles)
            self.steps += 1
            return
        if self._outside:
            pending, self._outside = self._outside, []
            own = self._admit(pending)
        if self.count:
            now = self.clock()  # type: ignore[misc]
            x, u = self.x, self.u
            due = ((now - u[SPL] > u[OFL]) | (now - u[HBL] > u[HBT])
                   | (x[ST] + self.dt - u[STAMP] > u[GTO]) | (x[PZ] > u[FLOOR]))
            due &= self.active
            if due.any():
                for k in np.flatnonzero(due).tolist():
                    self.release(vehicles[k])  # its own step branches here
                own.extend(self._outside)
                self._outside = []
            if self.count:
                self.array_steps += self.count
                with np.errstate(all="ignore"):
                    self._advance()
        for k in own:
            vehicles[k].step()
        self.own_steps += len(own)
        self._outside = own
        self.steps += 1
        self.telemetry.new_state()
        if self.steps % REFRESH_STEPS == 0 and self.count:
            self.refresh_all()

    def _shaped(self) -> tuple[np.ndarray, np.ndarray]:
        """The shaped horizontal acceleration target of this step (ControlLaw.shape_accel)."""
        x, u = self.x, self.u
        sx, sy = x[SX], x[SY]
        dx = (u[TAX] - sx) * u[SHK]
        dy = (u[TAY] - sy) * u[SHK]
        jerk = u[JERK]
        if jerk.any():
            dx, dy = _limit_norm(dx, dy, jerk)
        return sx + dx, sy + dy

    def _ap_accel_z(self) -> np.ndarray:
        """ArduPilot's acceleration target (GUID_OPTIONS 32): integrated into its vertical
        velocity and position targets, which the vertical controller tracks (the
        horizontal position error is zero: the target is the estimate); the horizontal
        targets become the estimate and the velocity. The vertical command."""
        x, u = self.x, self.u
        g = self.gains
        assert g is not None
        dt = self.dt
        tvz = x[TVZ]
        tvz[:] = _clamp(tvz + u[TAZ] * dt, -u[VUP], u[VDN])
        tpz = x[TPZ]
        tpz += tvz * dt
        ez = x[PZ] + u[OFZ]
        wvz = _clamp(tvz + _sqrt_controller(tpz - ez, g.kp_z, g.position_accel),
                     -u[VUP], u[VDN])
        cz = u[TAZ] + g.kv_z * (wvz - x[VZ])
        x[TPX] = x[PX] + u[OFX]
        x[TPY] = x[PY] + u[OFY]
        x[TVX] = x[VX]
        x[TVY] = x[VY]
        return cz

    def _control(self) -> tuple[np.ndarray, ...]:
        """pos_vel_control with the batch's gains (position where HASPOS), plus the
        velocity integral; the command and the new integral (None without one)."""
        x, u = self.x, self.u
        g = self.gains
        assert g is not None
        dt = self.dt
        vx0, vy0, vz0 = x[VX], x[VY], x[VZ]
        has_pos = u[HASPOS] > 0.0
        ex, ey = u[CPX] - (x[PX] + u[OFX]), u[CPY] - (x[PY] + u[OFY])
        eh = np.hypot(ex, ey)
        near = (eh > 1e-9) & has_pos
        vh = _sqrt_controller(eh, g.kp_xy, g.position_accel)
        safe_eh = np.where(near, eh, 1.0)
        wvx = u[CVX] + np.where(near, vh * ex / safe_eh, 0.0)
        wvy = u[CVY] + np.where(near, vh * ey / safe_eh, 0.0)
        wvz = u[CVZ] + np.where(has_pos, _sqrt_controller(u[CPZ] - (x[PZ] + u[OFZ]), g.kp_z,
                                                          g.position_accel), 0.0)
        wvx, wvy = _limit_norm(wvx, wvy, u[VXY])
        wvz = _clamp(wvz, -u[VUP], u[VDN])
        cax, cay, caz = u[CAX], u[CAY], u[CAZ]
        cmdx = cax + g.kv_xy * (wvx - vx0)
        cmdy = cay + g.kv_xy * (wvy - vy0)
        cmdz = caz + g.kv_z * (wvz - vz0)
        if g.ki_xy <= 0.0 and g.ki_z <= 0.0:
            return cmdx, cmdy, cmdz, None, None, None
        nix = _clamp(x[IX] + g.ki_xy * (cmdx - cax) / g.kv_xy * dt,
                     -INTEGRAL_MAX_XY, INTEGRAL_MAX_XY)
        niy = _clamp(x[IY] + g.ki_xy * (cmdy - cay) / g.kv_xy * dt,
                     -INTEGRAL_MAX_XY, INTEGRAL_MAX_XY)
        niz = _clamp(x[IZ] + g.ki_z * (cmdz - caz) / g.kv_z * dt,
                     -g.integral_max_z, g.integral_max_z)
        return cmdx + nix, cmdy + niy, cmdz + niz, nix, niy, niz

    def _advance(self) -> None:
        """The arithmetic of :meth:`Vehicle.step` for every row (rows outside are computed
        too and ignored: they are overwritten when their vehicle comes back). A kind that
        no row flies is not computed; with one kind no merging is needed."""
        x, u = self.x, self.u
        dt = self.dt
        _, n_ap, n_open, n_ctl = self._kinds
        x[ST] += dt
        shaping = n_ap or n_open
        if shaping:
            nsx, nsy = self._shaped()
        if n_ctl:
            cmdx, cmdy, cmdz, nix, niy, niz = self._control()
        if n_ap:
            apz = self._ap_accel_z()
        if (n_ap > 0) + (n_open > 0) + (n_ctl > 0) == 1:
            if n_ctl:
                cx, cy, cz = cmdx, cmdy, cmdz
                if nix is not None:
                    x[IX], x[IY], x[IZ] = nix, niy, niz
            else:
                cx, cy, cz = nsx, nsy, (apz if n_ap else u[TAZ])
                x[SX], x[SY], x[SHAT] = nsx, nsy, x[ST]
        else:  # kinds merged row by row
            kind = u[KIND]
            is_ctl = kind == _CONTROL
            cx = np.where(is_ctl, cmdx, nsx) if n_ctl else nsx
            cy = np.where(is_ctl, cmdy, nsy) if n_ctl else nsy
            cz = u[TAZ]
            if n_ap:
                cz = np.where(kind == _AP_ACCEL, apz, cz)
            if n_ctl:
                cz = np.where(is_ctl, cmdz, cz)
                x[SX] = np.where(is_ctl, x[SX], nsx)
                x[SY] = np.where(is_ctl, x[SY], nsy)
                x[SHAT] = np.where(is_ctl, x[SHAT], x[ST])
                if nix is not None:
                    x[IX] = np.where(is_ctl, nix, x[IX])
                    x[IY] = np.where(is_ctl, niy, x[IY])
                    x[IZ] = np.where(is_ctl, niz, x[IZ])
            else:
                x[SX], x[SY], x[SHAT] = nsx, nsy, x[ST]
        x[CX], x[CY], x[CZ] = cx, cy, cz
        # the point mass (armed, in the air): tilt and climb limits, the lag, drag, speed
        hx, hy = _limit_norm(cx, cy, u[HACC])
        k = u[TAUK]
        acc = x[AX:AZ + 1]
        acc[0] += (hx - acc[0]) * k
        acc[1] += (hy - acc[1]) * k
        acc[2] += (_clamp(cz, -u[CLIMB], GRAVITY) - acc[2]) * k
        vel = x[VX:VZ + 1]
        nv = vel + (acc + u[DRAG] * (u[WN:WZ + 1] - vel)) * dt
        speed = u[SPEED]
        nvx, nvy = _limit_norm(nv[0], nv[1], speed)
        vel[0], vel[1] = nvx, nvy
        vel[2] = _clamp(nv[2], -speed, speed * 2.0)
        x[PX:PZ + 1] += vel * dt
        yaw = x[YAW]
        yaw[:] = (yaw + x[YAWR] * dt + math.pi) % _TWO_PI - math.pi
        # the yaw loop: a commanded rate, or toward the yaw target (the target's yaw if it
        # has one: ControlLaw.yaw sets it every step)
        target = u[YTGT]
        x[YT] = np.where(np.isnan(target), x[YT], target)
        slew = u[SLEW]
        rate = _clamp(YAW_GAIN * ((x[YT] - yaw + math.pi) % _TWO_PI - math.pi), -slew, slew)
        x[YAWR] = np.where(u[RATEMODE] > 0.0, u[YRC], rate)
        # the battery
        amps = CURRENT_HOVER + CURRENT_PER_ACCEL * np.hypot(acc[0], acc[1])
        x[CUR] = amps
        used = amps * dt / 3.6
        x[MAH] += used
        soc = x[SOC] - used / u[CAP]
        x[SOC] = np.where(soc > 0.0, soc, 0.0)
