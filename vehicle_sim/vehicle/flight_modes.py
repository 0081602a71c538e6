"""One class per flight mode, as ArduCopter's ``Mode``: enter, run, exit, predicates.

A vehicle holds one instance of each mode its flavour has (:func:`build_modes`); the
mode table in :mod:`vehicle_sim.modes` names each mode's class by its ``behaviour``.
:meth:`FlightMode.run` is called every physics step while armed and returns the
acceleration command (NED m/s^2). Adding a mode: subclass :class:`FlightMode`, register
it in :data:`BEHAVIOURS`, and give it a row in the flavour's mode table.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from vehicle_sim import modes as fm
from vehicle_sim.physics import clamp, limit_norm2
from vehicle_sim.vehicle.control import IDLE, Accel
from vehicle_sim.vehicle.setpoints import MASK_POSITION, MASK_VELOCITY
from vehicle_sim.vehicle.state import (
    ACCELERATION,
    NO_TARGET,
    POSITION,
    POSITION_VELOCITY,
    TAKEOFF,
    VELOCITY,
    YAW_ONLY,
    Target,
)

if TYPE_CHECKING:
    from vehicle_sim.vehicle.core import Vehicle

GUID_OPTION_NO_POS_XY = 16  # GUID_OPTIONS: do not stabilise position XY
GUID_OPTION_NO_VEL_XY = 32  # GUID_OPTIONS: do not stabilise velocity XY
RTL_CLIMB_REACHED = 0.3  # m below the return altitude that ends the climb
RTL_OVERHEAD = 0.5  # m and m/s over home that end the return leg
OFFBOARD_LIFT_ACC = -0.5  # m/s^2 up: an offboard acceleration that leaves the ground
OFFBOARD_LIFT_VEL = -0.3  # m/s up: an offboard velocity that leaves the ground
OFFBOARD_LIFT_POS = 0.3  # m above the vehicle: an offboard position that leaves the ground


class FlightMode:
    """A flight mode of one vehicle. Subclasses override the hooks they need."""

    manual = False  # MANUAL_INPUT in the HEARTBEAT instead of GUIDED
    follows_target_yaw = False  # yaw from the external target's yaw / yaw rate
    needs_offboard_signal = False  # entering and staying need PX4's offboard signal
    takes_guided_items = False  # ArduPilot's guided MISSION_ITEM (current 2) is taken

    def __init__(self, vehicle: Vehicle, spec: fm.ModeSpec) -> None:
        self.v = vehicle
        self.spec = spec
        self.custom_mode = spec.custom_mode
        self.name = spec.name
        self.base_flags = vehicle.flavour.base_flags(spec, self.manual)

    def allows_arming(self) -> bool:
        """Arming is allowed in this mode."""
        return self.spec.armable

    def entry_refusal(self) -> str | None:
        """Why the mode cannot be entered now (a STATUSTEXT), or None."""
        return None

    def arming_refusal(self) -> str | None:
        """A mode-specific reason to refuse arming now, or None: what would keep the mode
        from being entered (PX4 enters any mode while disarmed and checks at arming)."""
        return self.entry_refusal()

    def is_landing(self) -> bool:
        """The mode is descending to land (MAV_LANDED_STATE_LANDING)."""
        return False

    def is_taking_off(self) -> bool:
        """The mode is climbing out (MAV_LANDED_STATE_TAKEOFF)."""
        return False

    def lands(self) -> bool:
        """The mode ends on the ground (LAND, RTL): a touchdown in it is a landing."""
        return False

    def allows_speed_change(self) -> bool:
        """MAV_CMD_DO_CHANGE_SPEED applies in this mode (ArduCopter's set_speed_xy)."""
        return False

    def enter(self) -> None:
        """Called when the vehicle switches into the mode."""

    def exit(self) -> None:
        """Called when the vehicle switches out of the mode."""

    def on_arm(self) -> None:
        """Called when the vehicle arms in this mode."""

    def run(self, dt: float) -> Accel:
        """The acceleration command of one step (armed); idle on the ground."""
        if self.v.landed:
            return IDLE
        return self.fly(dt)

    def fly(self, dt: float) -> Accel:
        """The acceleration command of one step in the air."""
        return self.v.control.hold(self.v.hold_target)


class Hold(FlightMode):
    """Position hold at the stopping point (LOITER, POSHOLD, BRAKE; PX4 HOLD)."""

    def enter(self) -> None:
        self.v.hold_target = self.v.control.stopping_point()

    def on_arm(self) -> None:
        self.v.hold_target = list(self.v.pm.pos)


class Position(Hold):
    """PX4 POSCTL: holds position with the sticks centred while a manual control signal
    comes; without one (no MANUAL_CONTROL or RC_CHANNELS_OVERRIDE for ``COM_RC_LOSS_T``)
    its stick flight tasks cannot start and FlightModeManager falls back to
    FlightTaskDescend, still in POSCTL: a level descent at MPC_LAND_SPEED with no
    horizontal command (:meth:`PositionControl.descend`) down to the land detector. The
    real PX4 1.16 SIH does so after an offboard loss with COM_OBL_RC_ACT 0 and no RC.
    EXTENDED_SYS_STATE stays IN_AIR (PX4 reports LANDING only in auto modes). Armed and
    without the signal, a mode change or arming into it is refused (commander's mode check
    "No manual control input" clears its can-run and arming bits); the failsafe's fallback
    is not a user's mode change and is never refused."""

    def __init__(self, vehicle: Vehicle, spec: fm.ModeSpec) -> None:
        super().__init__(vehicle, spec)
        self.descending = False

    def _signal_lost(self) -> bool:
        return self.v.rc.signal_lost(self.v.params["COM_RC_LOSS_T"])

    def entry_refusal(self) -> str | None:
        if self.v.failsafes.offboard_failsafe or not self._signal_lost():
            return None
        return "Switching to Position is currently not available"

    def arming_refusal(self) -> str | None:
        return "Arming denied: no manual control input" if self._signal_lost() else None

    def enter(self) -> None:
        super().enter()
        self.descending = False

    def fly(self, dt: float) -> Accel:
        v = self.v
        if self._signal_lost():
            self.descending = True
            return v.control.descend()
        if self.descending:  # the sticks are back: the position task starts where it is
            self.descending = False
            v.hold_target = v.control.stopping_point()
        return v.control.hold(v.hold_target)


class Manual(Hold):
    """A stick mode with no sticks: holds altitude and damps velocity (STABILIZE, ...)."""

    manual = True


class Guided(FlightMode):
    """ArduPilot GUIDED: external position / velocity / acceleration targets, takeoff."""

    follows_target_yaw = True
    takes_guided_items = True

    def allows_speed_change(self) -> bool:
        return True

    def enter(self) -> None:
        v = self.v
        v.target = Target()
        v.hold_target = v.control.stopping_point()

    def on_arm(self) -> None:
        self.v.hold_target = list(self.v.pm.pos)

    def run(self, dt: float) -> Accel:
        v = self.v
        if v.target.kind == TAKEOFF:
            reached, cmd = v.control.takeoff()
            if reached:
                v.target = Target(POSITION, list(v.hold_target), stamp=v.sim_time,
                                  type_mask=MASK_POSITION)
            return cmd
        return FlightMode.run(self, dt)

    def fly(self, dt: float) -> Accel:
        v = self.v
        t = v.target
        ctl = v.control
        if t.kind in (VELOCITY, ACCELERATION, POSITION_VELOCITY) and \
                v.sim_time - t.stamp > v.params["GUID_TIMEOUT"]:
            # GUID_TIMEOUT: velocity and acceleration targets zeroed, stays in GUIDED
            v.target = t = Target(VELOCITY, None, stamp=v.sim_time, type_mask=MASK_VELOCITY)
            v.telemetry.statustext("Guided: setpoint timeout, stopping", key="guid_to",
                                   min_interval=1.0)
        if t.kind == NO_TARGET:
            return ctl.hold(v.hold_target)
        if t.kind == POSITION:
            return ctl.to(tuple(t.pos), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # type: ignore[arg-type]
        if t.kind == POSITION_VELOCITY:
            return ctl.to(tuple(t.pos), tuple(t.vel), tuple(t.acc))  # type: ignore[arg-type]
        if t.kind == VELOCITY:
            return ctl.to(None, tuple(t.vel), tuple(t.acc))  # type: ignore[arg-type]
        return self._accel(dt)

    def _accel(self, dt: float) -> Accel:
        """Acceleration target: integrated into the velocity and position targets."""
        v = self.v
        t = v.target
        ctl = v.control
        vxy, vup, vdn = ctl.speeds()
        est = v.estimated_position()
        opts = int(v.params["GUID_OPTIONS"])
        a, pv, pp = t.acc, t.vel, t.pos
        assert pp is not None
        pv[0] += a[0] * dt
        pv[1] += a[1] * dt
        pv[2] += a[2] * dt
        pv[0], pv[1] = limit_norm2(pv[0], pv[1], vxy)
        pv[2] = clamp(pv[2], -vup, vdn)
        pp[0] += pv[0] * dt
        pp[1] += pv[1] * dt
        pp[2] += pv[2] * dt
        cz = ctl.to((est[0], est[1], pp[2]), (0.0, 0.0, pv[2]), (0.0, 0.0, a[2]))[2]
        if opts & GUID_OPTION_NO_VEL_XY:
            pp[0], pp[1] = est[0], est[1]
            pv[0], pv[1] = v.pm.vel[0], v.pm.vel[1]
            return (*ctl.shape_accel(a[0], a[1]), cz)
        if opts & GUID_OPTION_NO_POS_XY:
            pp[0], pp[1] = est[0], est[1]
        c = ctl.to((pp[0], pp[1], pp[2]), (pv[0], pv[1], 0.0), (a[0], a[1], 0.0))
        return (c[0], c[1], cz)


class Offboard(FlightMode):
    """PX4 OFFBOARD: external setpoints; entering and arming need the offboard signal."""

    follows_target_yaw = True
    needs_offboard_signal = True

    def arming_refusal(self) -> str | None:
        if not self.v.offboard_signal_ok():
            return "Arming denied: no offboard signal"
        return None

    def enter(self) -> None:
        self.v.failsafes.offboard_failsafe = False

    def run(self, dt: float) -> Accel:
        """PX4's smooth take-off first (:mod:`vehicle_sim.vehicle.takeoff_ramp`): no thrust
        until the ramp begins, then the setpoints under the ramped climb limit."""
        v = self.v
        ramp = v.control.takeoff_ramp
        ramp.update(v.armed, v.sim_time - v.armed_at >= v.params["COM_SPOOLUP_TIME"],
                    v.landed, self._wants_up())
        if not ramp.taken_off:
            v.control.reset_integral()
            return IDLE
        return self.fly(dt)

    def _wants_up(self) -> bool:
        """The setpoint asks to leave the ground (PX4's ``want_takeoff`` in OFFBOARD)."""
        v = self.v
        t = v.target
        return ((t.kind == ACCELERATION and t.acc[2] < OFFBOARD_LIFT_ACC)
                or (t.kind in (VELOCITY, POSITION_VELOCITY) and t.vel[2] < OFFBOARD_LIFT_VEL)
                or (t.kind in (POSITION, POSITION_VELOCITY) and t.pos is not None
                    and t.pos[2] < v.pm.pos[2] - OFFBOARD_LIFT_POS))

    def fly(self, dt: float) -> Accel:
        v = self.v
        t = v.target
        ctl = v.control
        ramp = ctl.takeoff_ramp
        v_up = ramp.up_limit(dt, v.params["MPC_TKO_RAMP_T"], v.params["MPC_Z_VEL_P_ACC"],
                             ctl.speeds()[1])
        if t.kind == ACCELERATION:  # open loop: PX4 adds no position or velocity feedback
            return (*ctl.shape_accel(t.acc[0], t.acc[1]), t.acc[2])
        # on the ramp a setpoint with a velocity loses its vertical acceleration
        acc = (t.acc[0], t.acc[1], 0.0) if ramp.ramping else tuple(t.acc)
        if t.kind in (POSITION, POSITION_VELOCITY, YAW_ONLY):
            est = v.estimated_position()
            return ctl.to(tuple(t.pos or est), tuple(t.vel), acc, v_up)  # type: ignore[arg-type]
        if t.kind == VELOCITY:
            return ctl.to(None, tuple(t.vel), acc, v_up)  # type: ignore[arg-type]
        return ctl.hold(v.hold_target)


class Takeoff(FlightMode):
    """PX4 AUTO_TAKEOFF: climb to MIS_TAKEOFF_ALT (or the commanded one), then HOLD."""

    def is_taking_off(self) -> bool:
        return True

    def enter(self) -> None:
        v = self.v
        alt = v.takeoff_alt or v.params["MIS_TAKEOFF_ALT"]
        if v.armed:
            v.start_takeoff(alt)
        else:
            v.takeoff_alt = alt

    def on_arm(self) -> None:
        self.v.start_takeoff(self.v.takeoff_alt)

    def run(self, dt: float) -> Accel:
        v = self.v
        reached, cmd = v.control.takeoff()
        if reached:
            tgt = v.hold_target
            v.set_mode(v.flavour.hold_mode)
            v.hold_target = tgt
        return cmd


class Land(FlightMode):
    """LAND: descend where the mode was entered, at the flavour's landing speed."""

    def is_landing(self) -> bool:
        return True

    def lands(self) -> bool:
        return True

    def enter(self) -> None:
        self.v.hold_target = list(self.v.pm.pos)

    def fly(self, dt: float) -> Accel:
        return self.v.control.land(self.v.hold_target)


class Rtl(FlightMode):
    """RTL: climb to the return altitude, fly home, descend and land."""

    CLIMB, RETURN, DESCEND = "climb", "return", "descend"

    def __init__(self, vehicle: Vehicle, spec: fm.ModeSpec) -> None:
        super().__init__(vehicle, spec)
        self.phase = self.CLIMB

    def is_landing(self) -> bool:
        return self.phase == self.DESCEND

    def lands(self) -> bool:
        return True

    def enter(self) -> None:
        self.phase = self.CLIMB
        self.v.hold_target = list(self.v.pm.pos)

    def fly(self, dt: float) -> Accel:
        v = self.v
        ctl = v.control
        rtl_alt, speed = v.flavour.rtl_settings(v.params)
        if self.phase == self.CLIMB:
            alt = max(rtl_alt, -v.hold_target[2])
            if v.altitude >= alt - RTL_CLIMB_REACHED:
                self.phase = self.RETURN
                v.hold_target = [0.0, 0.0, -alt]
            return ctl.hold([v.hold_target[0], v.hold_target[1], -alt])
        if self.phase == self.RETURN:
            est = v.estimated_position()
            if math.hypot(est[0], est[1]) < RTL_OVERHEAD and \
                    math.hypot(*v.pm.vel[:2]) < RTL_OVERHEAD:
                self.phase = self.DESCEND
            return ctl.hold([0.0, 0.0, v.hold_target[2]], speed)
        return ctl.land([0.0, 0.0])


class Auto(FlightMode):
    """ArduPilot AUTO / PX4 AUTO.MISSION: fly the stored mission.

    The executor (:mod:`vehicle_sim.mission`) says what to fly each step; this mode flies
    it with the shared controllers. Touchdown is the executor's to judge (ArduPilot
    disarms at the mission's end, PX4 auto-disarms), so :meth:`lands` stays False.
    """

    def __init__(self, vehicle: Vehicle, spec: fm.ModeSpec) -> None:
        super().__init__(vehicle, spec)
        self.kind = "idle"
        self._rtl = Rtl(vehicle, spec)

    def entry_refusal(self) -> str | None:
        missions = self.v.missions
        return missions.service.entry_refusal(missions.state())

    def is_taking_off(self) -> bool:
        return self.kind == "takeoff"

    def is_landing(self) -> bool:
        return self.kind == "land" or (self.kind == "rtl" and self._rtl.is_landing())

    def enter(self) -> None:
        self.kind = "idle"
        self.v.hold_target = self.v.control.stopping_point()
        self.v.missions.service.start(self.v.missions.state())

    def exit(self) -> None:
        self.v.missions.service.stop()

    def run(self, dt: float) -> Accel:
        v = self.v
        action = v.missions.service.step(v.missions.state(), v.now)
        if action.kind != self.kind:
            self.kind = action.kind
            if action.kind == "rtl":
                self._rtl.enter()
        if action.kind == "idle":
            return IDLE
        if action.kind == "takeoff":
            if v.landed:
                v.land_detector.lift_off()
            return v.control.climb_to(action.target, action.speed)
        if v.landed:
            return IDLE
        if action.kind == "land":
            return v.control.land(list(action.target))
        if action.kind == "rtl":
            return self._rtl.fly(dt)
        return v.control.hold(list(action.target), action.speed)


BEHAVIOURS: dict[str, type[FlightMode]] = {
    "manual": Manual, "hold": Hold, "position": Position, "guided": Guided,
    "offboard": Offboard, "takeoff": Takeoff, "land": Land, "rtl": Rtl, "auto": Auto,
}


def build_modes(vehicle: Vehicle) -> dict[int, FlightMode]:
    """One instance of every mode of ``vehicle``'s flavour, by custom_mode."""
    return {cm: BEHAVIOURS[spec.behaviour](vehicle, spec)
            for cm, spec in vehicle.flavour.modes.items()}
