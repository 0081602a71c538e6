"""Position control shared by the flight modes (NED, SI): hold, land, takeoff, yaw.

Each function returns the acceleration command (NED m/s^2, gravity included in z) that
:meth:`vehicle_sim.physics.PointMass.step` takes. Speed limits come from the flavour's
parameters (``WPNAV_*`` or ``MPC_*``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vehicle_sim.physics import GRAVITY, clamp, pos_vel_control
from vehicle_sim.vehicle.state import wrap_pi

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


class PositionControl:
    """The controllers of one vehicle."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        # MAV_CMD_DO_CHANGE_SPEED: (horizontal, climb, descent) m/s, None = the parameter's
        self.speed_override: list[float | None] = [None, None, None]
        self.yaw_slew = YAW_RATE_MAX  # rad/s toward the yaw target (CONDITION_YAW's rate)

    def speeds(self) -> tuple[float, float, float]:
        """(horizontal, climb, descent) limits, m/s."""
        vxy, vup, vdn = self.v.flavour.speeds(self.v.params)
        o = self.speed_override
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

    def hold(self, target: list[float], v_xy: float | None = None) -> Accel:
        """Fly to and hold ``target`` (NED m) at up to ``v_xy`` m/s (default: the limit)."""
        vxy, vup, vdn = self.speeds()
        est = list(self.v.estimated_position())
        return pos_vel_control(est, self.v.pm.vel, (target[0], target[1], target[2]),
                               ZERO, ZERO, v_xy or vxy, vup, vdn)

    def to(self, pos: tuple[float, float, float] | None, vel: tuple[float, float, float],
           acc: tuple[float, float, float]) -> Accel:
        """Track ``pos`` (None: velocity only) with feed-forward ``vel`` and ``acc``."""
        vxy, vup, vdn = self.speeds()
        return pos_vel_control(list(self.v.estimated_position()), self.v.pm.vel, pos, vel,
                               acc, vxy, vup, vdn)

    def land(self, xy: list[float]) -> Accel:
        """Descend at the flavour's landing speed over ``xy`` (NED m)."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vland = v.flavour.land_speed(v.params, v.altitude, vdn)
        est = v.estimated_position()
        return pos_vel_control(list(est), v.pm.vel, (xy[0], xy[1], est[2]),
                               (0.0, 0.0, vland), ZERO, vxy, vup, max(vdn, vland))

    def takeoff(self) -> tuple[bool, Accel]:
        """Climb to the takeoff altitude over the takeoff point; (reached, command)."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vup = v.flavour.takeoff_climb_speed(v.params, vup)
        tgt = [v.takeoff_xy[0], v.takeoff_xy[1], -v.takeoff_alt]
        if v.altitude >= v.takeoff_alt - TAKEOFF_REACHED:
            v.hold_target = tgt
            return True, self.hold(tgt)
        return False, pos_vel_control(list(v.estimated_position()), v.pm.vel,
                                      (tgt[0], tgt[1], tgt[2]), ZERO, ZERO, vxy, vup, vdn)

    def climb_to(self, target: tuple[float, float, float], v_xy: float | None = None) -> Accel:
        """Fly to ``target`` (NED m) at the flavour's takeoff climb speed (missions)."""
        v = self.v
        vxy, vup, vdn = self.speeds()
        vup = v.flavour.takeoff_climb_speed(v.params, vup)
        return pos_vel_control(list(v.estimated_position()), v.pm.vel, target, ZERO, ZERO,
                               v_xy or vxy, vup, vdn)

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
        pm.yaw_rate = clamp(YAW_GAIN * wrap_pi(v.yaw_target - pm.yaw), -self.yaw_slew,
                            self.yaw_slew)
