"""PX4's smooth take-off under position control (``mc_pos_control``'s ``TakeoffHandling``).

From the PX4 v1.16 sources (``Takeoff.cpp``, ``MulticopterPositionControl.cpp``), as the
shared PX4 SIH build flies an OFFBOARD climb from the ground:

- disarmed -> spool-up when armed: the motors spin up for ``COM_SPOOLUP_TIME`` s, and
  until the ramp begins the controller gets no setpoint but a large downward
  acceleration (no thrust) and its integrators are reset;
- ready -> ramp-up once a fresh setpoint asks to go up (position above, upward velocity or
  acceleration): for ``MPC_TKO_RAMP_T`` s the upward velocity limit rises linearly from
  ``-g / MPC_Z_VEL_P_ACC`` (a downward demand that keeps the vehicle on the ground) to
  ``MPC_Z_VEL_MAX_UP``, and a setpoint with a velocity loses its vertical acceleration
  feed-forward ("make sure takeoff ramp is not amended by acceleration feed-forward");
- flight after the ramp; landed again -> ready (the next take-off ramps again). A vehicle
  that is airborne already when OFFBOARD starts (it took off in another mode) is in flight.

Measured on the shared PX4 v1.16 SIH with the agent's OFFBOARD climb: armed at 2.5 s,
POSITION_TARGET_LOCAL_NED's vz from -2.2 m/s (down) rising 1.7 m/s per second to the
3.0 m/s cap, lift-off 2.2 s after arming. Units: s, m/s; vertical speeds positive up.
"""

from __future__ import annotations

import enum

from vehicle_sim.physics import GRAVITY


class TakeoffState(enum.IntEnum):
    """PX4's ``TakeoffState``, in its order."""

    DISARMED = 0
    SPOOLUP = 1
    READY = 2
    RAMPUP = 3
    FLIGHT = 4


class TakeoffRamp:
    """The take-off state of one vehicle and its upward velocity limit."""

    def __init__(self) -> None:
        self.state = TakeoffState.DISARMED
        self.progress = 0.0  # of the ramp, 0..1

    def update(self, armed: bool, spooled: bool, landed: bool, want_takeoff: bool) -> None:
        """Advance the state: ``spooled`` once armed for ``COM_SPOOLUP_TIME``;
        ``want_takeoff``: a fresh setpoint asks to go up."""
        if not armed:
            self.state = TakeoffState.DISARMED
            return
        if self.state is TakeoffState.DISARMED:
            self.state = TakeoffState.SPOOLUP
        if self.state < TakeoffState.RAMPUP and not landed:
            # already flying (taken off in another mode, whose ramp this does not track)
            self.state = TakeoffState.FLIGHT
            return
        if self.state is TakeoffState.SPOOLUP and spooled:
            self.state = TakeoffState.READY
        if self.state is TakeoffState.READY and want_takeoff:
            self.state = TakeoffState.RAMPUP
            self.progress = 0.0
        if self.state is TakeoffState.RAMPUP and self.progress >= 1.0:
            self.state = TakeoffState.FLIGHT
        if self.state is TakeoffState.FLIGHT and landed:
            self.state = TakeoffState.READY

    @property
    def taken_off(self) -> bool:
        """The ramp has begun: the controller flies the setpoints."""
        return self.state >= TakeoffState.RAMPUP

    @property
    def ramping(self) -> bool:
        """The upward velocity limit is still ramping up."""
        return self.state is TakeoffState.RAMPUP

    def up_limit(self, dt: float, ramp_time: float, vz_p: float, v_up: float) -> float:
        """The upward velocity limit (m/s) for this step of ``dt`` s: ``v_up`` in flight,
        on the ramp from ``-g / vz_p`` (``vz_p``: MPC_Z_VEL_P_ACC, 1/s) over ``ramp_time``
        s (MPC_TKO_RAMP_T), and its start before the ramp."""
        start = -GRAVITY / max(vz_p, 0.01)
        if self.state < TakeoffState.RAMPUP:
            return start
        if self.state is TakeoffState.RAMPUP:
            self.progress = self.progress + dt / ramp_time if ramp_time > dt else 1.0
            if self.progress < 1.0:
                return start + self.progress * (v_up - start)
        return v_up
