"""vehicle_sim's PX4 OFFBOARD take-off follows PX4's ``TakeoffHandling``: no thrust while
the motors spool up after arming, then a climb limit ramped from a downward demand to
MPC_Z_VEL_MAX_UP over MPC_TKO_RAMP_T, with the setpoint's vertical acceleration dropped on
the ramp. In-process, on a fake clock (simulated seconds)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.fleet import DEFAULT_HOME
from vehicle_sim.physics import GRAVITY
from vehicle_sim.vehicle.takeoff_ramp import TakeoffRamp, TakeoffState

DT = 0.01  # s
MASK_POS_VEL_ACC = 3072
GCS = ("127.0.0.1", 14550)


class _Sink:
    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        pass


class _Rig:
    """A PX4 vehicle on a fake clock and an encoder that talks to it."""

    def __init__(self) -> None:
        self.clock = [100.0]
        self.v = Vehicle(1, "px4", DEFAULT_HOME, dt=DT, clock=lambda: self.clock[0])
        self.v.set_param("SIM_BOOT_TIME", 0.0)
        self.v.attach(_Sink(), [])
        self.enc = mavlink.MAVLink(None, 255, 190)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.v.on_datagram(msg.pack(self.enc), GCS)

    def command(self, cmd: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def climb_setpoint(self) -> None:
        """The agent's form: position 10 m up, 3 m/s and 2 m/s^2 up (NED)."""
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, MASK_POS_VEL_ACC,
            0.0, 0.0, -10.0, 0.0, 0.0, -3.0, 0.0, 0.0, -2.0, 0.0, 0.0))

    def fly(self, seconds: float) -> list[tuple[float, float]]:
        """Step ``seconds`` streaming the setpoint at 20 Hz; (s since arming, climb m/s)."""
        out = []
        for i in range(round(seconds / DT)):
            if i % 5 == 0:
                self.climb_setpoint()
            self.clock[0] += DT
            self.v.step()
            self.v.service()
            out.append((self.v.sim_time - self.v.armed_at, -self.v.pm.vel[2]))
        return out


def _armed_in_offboard() -> _Rig:
    rig = _Rig()
    rig.fly(1.5)
    rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
    rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.v.armed and rig.v.mode_name == "OFFBOARD"
    return rig


def test_no_thrust_while_the_motors_spool_up() -> None:
    rig = _armed_in_offboard()
    spool = rig.v.params["COM_SPOOLUP_TIME"]
    track = rig.fly(spool - 0.05)
    assert all(climb == 0.0 for _, climb in track)
    assert rig.v.pm.on_ground and rig.v.landed
    assert rig.v.control.takeoff_ramp.state is TakeoffState.SPOOLUP


def test_the_climb_stays_under_the_ramped_limit_then_reaches_the_cap() -> None:
    rig = _armed_in_offboard()
    p = rig.v.params
    spool, ramp_t = p["COM_SPOOLUP_TIME"], p["MPC_TKO_RAMP_T"]
    v_max, start = p["MPC_Z_VEL_MAX_UP"], -GRAVITY / p["MPC_Z_VEL_P_ACC"]
    track = rig.fly(spool + ramp_t + 4.0)
    ramp = [(t, c) for t, c in track if spool < t < spool + ramp_t]
    # the limit (m/s up) at each moment of the ramp (below 0: pressed to the ground), plus
    # what the velocity loop's lag and the integral can add for a moment
    assert all(c <= max(start + (t - spool) / ramp_t * (v_max - start), 0.0) + 0.3
               for t, c in ramp)
    lift = next(t for t, c in track if c > 0.05)
    assert lift > spool + 0.5 * ramp_t * -start / (v_max - start)  # the limit turned up first
    after = [c for t, c in track if t > spool + ramp_t + 1.0]
    assert max(after) <= v_max + 0.05 and max(after) > 0.9 * v_max
    assert rig.v.control.takeoff_ramp.state is TakeoffState.FLIGHT


def test_an_airborne_vehicle_switched_to_offboard_flies_at_once() -> None:
    ramp = TakeoffRamp()
    ramp.update(armed=True, spooled=True, landed=False, want_takeoff=False)
    assert ramp.state is TakeoffState.FLIGHT and ramp.taken_off
    assert ramp.up_limit(DT, 3.0, 4.0, 3.0) == 3.0


def test_landing_rearms_the_ramp_and_disarming_resets_it() -> None:
    ramp = TakeoffRamp()
    ramp.update(armed=True, spooled=True, landed=True, want_takeoff=True)
    assert ramp.ramping
    for _ in range(400):
        ramp.up_limit(DT, 3.0, 4.0, 3.0)
    ramp.update(armed=True, spooled=True, landed=False, want_takeoff=False)
    assert ramp.state is TakeoffState.FLIGHT
    ramp.update(armed=True, spooled=True, landed=True, want_takeoff=False)
    assert ramp.state is TakeoffState.READY and not ramp.taken_off
    assert ramp.up_limit(DT, 3.0, 4.0, 3.0) < 0.0  # pressed to the ground
    ramp.update(armed=False, spooled=False, landed=True, want_takeoff=False)
    assert ramp.state is TakeoffState.DISARMED
