"""Position control shared by the flight modes (NED, SI): hold, land, takeoff, yaw.

Each function returns the acceleration command (NED m/s^2, gravity included in z) that
:meth:`vehicle_sim.physics.PointMass.step` takes. Speed limits come from the flavour's
parameters (``WPNAV_*`` or ``MPC_*``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vehicle_sim.physics import GRAVITY, clamp, limit_norm2, pos_vel_control
from vehicle_sim.vehicle.takeoff_ramp import TakeoffRamp

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

Accel = tuple[float, float, float]
IDLE: Accel = (0.0, 0.0, GRAVITY)  # motors at idle (or on the ground): no net command
ZERO = (0.0, 0.0, 0.0)
STOP_DECEL = 2.5  # m/s^2: deceleration assumed by the stopping point
TAKEOFF_REACHED = 0.1  # m below the takeoff altitude that counts as reached
YAW_GAIN = 2.0  # 1/s: yaw rate demand per rad of yaw error
YAW_RATE_MAX = 1.5  # rad/s toward a yaw target
YAW_RATE_CMD_MAX = 3.0  # rad/s of a commanded yaw rate


INTEGRAL_MAX_XY = 3.0  # m/s^2: anti-windup limit of the horizontal velocity integral


@dataclass(frozen=True)
class Gains:
    """The position controller's gains: position P (1/s), velocity P (1/s) and velocity I
    (1/s^2), horizontal and vertical. An I of 0 leaves the integral out (the flavour's
    choice: PX4's MPC_*_VEL_I_ACC cancel SIH's drag, ArduPilot SITL's is negligible).
    ``position_accel`` (m/s^2) is the braking of ArduPilot's square-root position
    controller; 0 makes the position loop a plain P (PX4's ``_positionControl``).
    ``integral_max_z`` (m/s^2) bounds the vertical integral (PX4: g)."""

    kp_xy: float = 1.0
    kv_xy: float = 2.5
    ki_xy: float = 0.0
    kp_z: float = 2.0
    kv_z: float = 4.0
    ki_z: float = 0.0
    position_accel: float = 2.5
    integral_max_z: float = 3.0


class PositionControl:
    """The controllers of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.gains = vehicle.flavour.gains(vehicle.params)
        # (horizontal, climb, descent) m/s from the parameters (the vehicle renews it
        # whenever a parameter is set)
        self.param_speeds = vehicle.flavour.speeds(vehicle.params)
        self.integral = [0.0, 0.0, 0.0]  # m/s^2 NED: the velocity loop's integral
        self.input_tc = 0.0  # s: SIM_AIN_TC
        self.input_jerk = 0.0  # m/s^3: SIM_AIN_JERK (0 = no limit)
        self.shaped = [0.0, 0.0]  # m/s^2 NED: the external acceleration target as passed on
        self._shaped_at = -1.0  # sim s of the last shaping step
        # MAV_CMD_DO_CHANGE_SPEED: (horizontal, climb, descent) m/s, None = the parameter's
        self.speed_override: list[float | None] = [None, None, None]
        self.yaw_slew = YAW_RATE_MAX  # rad/s toward the yaw target (CONDITION_YAW's rate)
        self.takeoff_ramp = TakeoffRamp()  # PX4's smooth take-off (OFFBOARD)

    def speeds(self) -> tuple[float, float, float]:
        """(horizontal, climb, descent) limits, m/s."""
        o = self.speed_override
        if o[0] is None and o[1] is None and o[2] is None:
            return self.param_speeds
        vxy, vup, vdn = self.param_speeds
        return (vxy if o[0] is None else o[0], vup if o[1] is None else o[1],
                vdn if o[2] is None else o[2])

    def reset_mode_settings(self) -> None:
        """A new mode starts with the parameters' speeds and yaw rate."""
        self.speed_override = [None, None, None]
        self.yaw_slew = YAW_RATE_MAX

    def stopping_point(self) -> list[float]:
        """Where the vehicle comes to rest braking at :data:`STOP_DECEL` (NED m)."""
        p, vel = self.v.pm.pos, self.v.pm.vel
        a = STOP_DECEL
        return [p[0] + vel[0] * abs(vel[0]) / (2 * a), p[1] + vel[1] * abs(vel[1]) / (2 * a),
                p[2] + vel[2] * abs(vel[2]) / (2 * a)]

    def control(self, pos: tuple[float, float, float] | None,
                vel: tuple[float, float, float], acc: tuple[float, float, float],
                v_xy: float, v_up: float, v_dn: float) -> Accel:
        """:func:`~vehicle_sim.physics.pos_vel_control` with the flavour's :class:`Gains`,
        plus the velocity error's integral when the gains have one (one call per step)."""
        v = self.v
        g = self.gains
        cmd = pos_vel_control(v.estimated_position(), v.pm.vel, pos, vel, acc, v_xy,
                              v_up, v_dn, g.kp_xy, g.kv_xy, g.kp_z, g.kv_z,
                              g.position_accel, g.position_accel)
        if g.ki_xy <= 0.0 and g.ki_z <= 0.0:
            return cmd
        i = self.integral
        dt = v.dt
        # the velocity error is the command's feedback part over the velocity gain
        i[0] = clamp(i[0] + g.ki_xy * (cmd[0] - acc[0]) / g.kv_xy * dt,
                     -INTEGRAL_MAX_XY, INTEGRAL_MAX_XY)
        i[1] = clamp(i[1] + g.ki_xy * (cmd[1] - acc[1]) / g.kv_xy * dt,
                     -INTEGRAL_MAX_XY, INTEGRAL_MAX_XY)
        i[2] = clamp(i[2] + g.ki_z * (cmd[2] - acc[2]) / g.kv_z * dt,
                     -g.integral_max_z, g.integral_max_z)
        return cmd[0] + i[0], cmd[1] + i[1], cmd[2] + i[2]

    def shape_accel(self, ax: float, ay: float) -> tuple[float, float]:
        """A horizontal external acceleration target (NED m/s^2) as the autopilot passes it
        to its attitude control: through a first-order lag (SIM_AIN_TC s) and changing at
        most SIM_AIN_JERK m/s^3 (ArduCopter's jerk-limited shaping; PX4's open-loop path).
        Measured on the firmware by ``swarm-bridge bench firmware``; restarts from the
        achieved acceleration when the previous step did not shape."""
        v = self.v
        s = self.shaped
        if v.sim_time - self._shaped_at > 1.5 * v.dt:
            s[0], s[1] = v.pm.acc[0], v.pm.acc[1]
        self._shaped_at = v.sim_time
        k = v.dt / max(self.input_tc, v.dt)
        dx, dy = (ax - s[0]) * k, (ay - s[1]) * k
        if self.input_jerk > 0.0:
            dx, dy = limit_norm2(dx, dy, self.input_jerk * v.dt)
        s[0] += dx
        s[1] += dy
        return s[0], s[1]

    def reset_integral(self) -> None:
        """Start the velocity integral afresh (at arming)."""
        self.integral = [0.0, 0.0, 0.0]

    def hold(self, target: list[float], v_xy: float | None = None) -> Accel:
        """Fly to and hold ``target`` (NED m) at up to ``v_xy`` m/s (default: the limit)."""
        vxy, vup, vdn = self.speeds()
        return self.control((target[0], target[1], target[2]), ZERO, ZERO, v_xy or vxy,
                            vup, vdn)

    def to(self, pos: tuple[float, float, float] | None, vel: tuple[float, float, float],
           acc: tuple[float, float, float], v_up: float | None = None) -> Accel:
        """Track ``pos`` (None: velocity only) with feed-forward ``vel`` and ``acc``;
        ``v_up`` (m/s up) replaces the climb speed limit (PX4's take-off ramp)."""
        vxy, vup, vdn = self.speeds()
        return self.control(pos, vel, acc, vxy, vup if v_up is None else v_up, vdn)

    def land(self, xy: list[float]) -> Accel:
        """Descend at the flavour's landing speed over ``xy`` (NED m)."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vland = v.flavour.land_speed(v.params, v.altitude, vdn)
        est = v.estimated_position()
        return self.control((xy[0], xy[1], est[2]), (0.0, 0.0, vland), ZERO, vxy, vup,
                            max(vdn, vland))

    def descend(self) -> Accel:
        """Descend level at the flavour's landing speed with no horizontal command (NED
        m/s^2): PX4's FlightTaskDescend (velocity [nan, nan, MPC_LAND_SPEED], acceleration
        [0, 0, nan]); a horizontal velocity is kept, slowed only by drag."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vland = v.flavour.land_speed(v.params, v.altitude, vdn)
        vel = v.pm.vel
        # the horizontal velocity target is the velocity itself: no horizontal feedback
        cz = self.control(None, (vel[0], vel[1], vland), ZERO, vxy, vup, max(vdn, vland))[2]
        return 0.0, 0.0, cz

    def takeoff(self) -> tuple[bool, Accel]:
        """Climb to the takeoff altitude over the takeoff point; (reached, command)."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vup = v.flavour.takeoff_climb_speed(v.params, vup)
        tgt = [v.takeoff_xy[0], v.takeoff_xy[1], -v.takeoff_alt]
        if v.altitude >= v.takeoff_alt - TAKEOFF_REACHED:
            v.hold_target = tgt
            return True, self.hold(tgt)
        return False, self.control((tgt[0], tgt[1], tgt[2]), ZERO, ZERO, vxy, vup, vdn)

    def climb_to(self, target: tuple[float, float, float], v_xy: float | None = None) -> Accel:
        """Fly to ``target`` (NED m) at the flavour's takeoff climb speed (missions)."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vup = v.flavour.takeoff_climb_speed(v.params, vup)
        return self.control(target, ZERO, ZERO, v_xy or vxy, vup, vdn)

    def yaw(self) -> None:
        """Set the airframe's yaw rate: the target's yaw rate, or toward the yaw target."""
        v = self.v
        pm = v.pm
        if not v.armed or v.landed:
            pm.yaw_rate = 0.0
            return
        t = v.target
        if v.flight_mode.follows_target_yaw:
            if t.yaw_rate is not None and t.yaw is None:
                pm.yaw_rate = clamp(t.yaw_rate, -YAW_RATE_CMD_MAX, YAW_RATE_CMD_MAX)
                return
            if t.yaw is not None:
                v.yaw_target = t.yaw
        rate = YAW_GAIN * ((v.yaw_target - pm.yaw + math.pi) % (2.0 * math.pi) - math.pi)
        slew = self.yaw_slew
        pm.yaw_rate = -slew if rate < -slew else slew if rate > slew else rate
