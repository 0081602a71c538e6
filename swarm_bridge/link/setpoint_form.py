"""The setpoint form each autopilot follows faithfully for the law's acceleration command.

The flock law assumes a double integrator: the vehicle's acceleration is the command.

- ArduPilot (GUIDED, GUID_OPTIONS bits 4+5): an acceleration-only
  SET_POSITION_TARGET_LOCAL_NED (type_mask 3135) is flown as that acceleration.
- PX4 (OFFBOARD): an acceleration-only setpoint is open loop. With position and velocity
  NaN, ``PositionControl::_positionControl`` / ``_velocityControl`` add no feedback
  (``ControlMath::addIfNotNanVector3f``) and ``_accelerationControl`` only turns the
  acceleration into a tilt and a collective thrust scaled by the hover-thrust estimate,
  so drag and any thrust or attitude bias act on the vehicle unopposed. Measured on PX4
  v1.16 SIH (``SIH_KDV`` = 1 N/(m/s) on ``SIH_MASS`` = 1 kg): a held 1 m/s^2 ends at
  1.0 m/s instead of growing, a first-order lag of 1 s. The agent therefore sends PX4 the
  state of a reference double integrator driven by the command -- position, velocity,
  and the command as acceleration feed-forward (SET_POSITION_TARGET_GLOBAL_INT, type_mask
  3072) -- so PX4's own position and velocity loops make the vehicle follow the ideal
  response, cancelling drag and biases; the reference starts at the measured state and is
  kept within ``max_offset`` / ``max_lead`` of it; on an axis where it is held at
  ``max_offset`` ahead of the vehicle (PX4's take-off spool-up and climb ramp hold the
  vehicle back) its velocity does not lead away from the vehicle's, so that PX4 does not
  later catch up with a wound-up reference and overshoot. On an axis where the vehicle
  keeps within ``relax_offset`` of it, its velocity also relaxes towards the measured one
  over ``relax_time``: the command reacts to the measured velocity only, and a reference
  velocity the measurement does not show would stay for good, flown faithfully by PX4.
  GLOBAL_POSITION_INT gives the velocity in whole cm/s, so a lone agent (no neighbours:
  the law only damps the velocity) had kept 0.48 cm/s from the end of its climb, its
  command exactly zero, and crept up 0.29 m a minute. (Further behind, the vehicle is
  catching up, faster than the reference: relaxing there would speed the reference up
  and overshoot the climb.) The measured velocity is the link's: the rate of the fix's
  position (:mod:`swarm_bridge.link.velocity`), not the rounded, biased report.

The form is chosen once per flavour (:func:`setpoint_form_for`): :class:`AccelerationForm`
for ArduPilot (and an unknown autopilot), :class:`FeedForwardForm` for PX4.

A brake (:func:`send_stop`, each form's ``stop``) is the same for both: a zero velocity in
SET_POSITION_TARGET_LOCAL_NED, type_mask 3527 (velocity only), which the autopilot's own
velocity loop holds for as long as it lasts, unlike an acceleration target, which it flies
open loop until the next setpoint or its timeout. ArduCopter (``handle_message_set_position
_target_local_ned``: position ignored, velocity used) calls ``ModeGuided::set_velaccel``
with a zero acceleration, and ``velaccel_control_run`` drives the velocity to zero (with
GUID_OPTIONS bit 5 its horizontal velocity error is reset each cycle, yet the shaped
acceleration towards the zero target still brakes); after GUID_TIMEOUT it zeroes the
target anyway. PX4 OFFBOARD with only the velocity set runs its velocity controller
(``offboard_control_mode.velocity``, position and acceleration NaN).

Frames: inputs in the swarm ENU frame (m, m/s, m/s^2); the setpoint goes out as NED
vectors and a geodetic (AMSL) position.
"""

from __future__ import annotations

import numpy as np

from swarm_bridge.frames import ENU_TO_NED, SwarmFrame
from swarm_bridge.link import modes
from swarm_bridge.link.interface import AutopilotLink, Vector3

MAX_OFFSET = 3.0
"""m: the reference position is kept this close to the measured position (per axis)."""
MAX_LEAD = 2.0
"""m/s: the reference velocity is kept this close to the measured velocity (per axis)."""
MAX_GAP = 0.5
"""s: after a longer pause between setpoints the reference restarts at the measurement."""
RELAX_TIME = 5.0
"""s: time constant over which the reference velocity relaxes towards the measured one."""
RELAX_OFFSET = 0.5
"""m: ... on an axis where the reference is this close to the measured position."""


ZERO_VELOCITY = np.zeros(3)
"""NED m/s of a brake setpoint."""


def send_stop(link: AutopilotLink) -> None:
    """Brake through the autopilot's own velocity loop: a zero-velocity LOCAL_NED setpoint."""
    link.send_velocity_ned(ZERO_VELOCITY)


class AccelerationForm:
    """The command as an acceleration-only LOCAL_NED setpoint (ArduPilot, type_mask 3135)."""

    def stop(self, link: AutopilotLink) -> None:
        """Send a brake (:func:`send_stop`)."""
        send_stop(link)

    def send(self, link: AutopilotLink, accel: Vector3, position: np.ndarray,
             velocity: np.ndarray, now: float) -> None:
        """Send ``accel`` (3,) m/s^2 ENU rotated to NED (its axes swapped and up negated,
        as :data:`~swarm_bridge.frames.ENU_TO_NED` turns them, without a matrix product);
        the state is not used."""
        east, north, up = accel
        link.send_accel_ned((north, east, 0.0 - up))


class FeedForwardForm:
    """The command as the state of a reference double integrator it drives, with the
    command as acceleration feed-forward (PX4, SET_POSITION_TARGET_GLOBAL_INT 3072).

    One instance per vehicle: it integrates the reference state between calls.
    """

    def __init__(self, frame: SwarmFrame, max_offset: float = MAX_OFFSET,
                 max_lead: float = MAX_LEAD, max_gap: float = MAX_GAP,
                 relax_time: float = RELAX_TIME, relax_offset: float = RELAX_OFFSET) -> None:
        self.frame = frame
        self.max_offset = float(max_offset)
        self.max_lead = float(max_lead)
        self.max_gap = float(max_gap)
        self.relax_time = float(relax_time)
        self.relax_offset = float(relax_offset)
        self._position: np.ndarray | None = None  # ENU m, reference
        self._velocity: np.ndarray | None = None  # ENU m/s, reference
        self._last: float | None = None  # s

    def stop(self, link: AutopilotLink) -> None:
        """Send a brake (:func:`send_stop`) and forget the reference: the vehicle leaves it,
        so the next command starts a new one at the measured state."""
        self._position = self._velocity = self._last = None
        send_stop(link)

    def send(self, link: AutopilotLink, accel: Vector3, position: np.ndarray,
             velocity: np.ndarray, now: float) -> None:
        """Advance the reference by ``accel`` (3,) m/s^2 and send it with ``accel`` as
        feed-forward; ``position`` (3,) m and ``velocity`` (3,) m/s (ENU) are measured."""
        acc = np.asarray(accel, dtype=float).reshape(3)
        pos = np.asarray(position, dtype=float).reshape(3)
        vel = np.asarray(velocity, dtype=float).reshape(3)
        if not all(np.all(np.isfinite(v)) for v in (acc, pos, vel)):
            raise ValueError(f"non-finite setpoint input: acceleration {acc.tolist()}, "
                             f"position {pos.tolist()}, velocity {vel.tolist()}")
        ref_pos, ref_vel = self.reference(acc, pos, vel, now)
        link.send_global_target(self.frame.to_geodetic(ref_pos), ENU_TO_NED @ ref_vel,
                                ENU_TO_NED @ acc)

    def reference(self, accel: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                  now: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance the reference double integrator by ``accel`` over the time since the
        last call, its velocity relaxing towards the measured ``velocity`` over
        ``relax_time`` where it is within ``relax_offset`` of ``position``, and return its
        (position, velocity), kept near the measurement."""
        gap = None if self._last is None else now - self._last
        self._last = now
        if (self._position is None or self._velocity is None or gap is None
                or not 0.0 <= gap <= self.max_gap):
            self._position, self._velocity = position.copy(), velocity.copy()
        else:
            ref_pos = self._position + self._velocity * gap + 0.5 * accel * gap ** 2
            ref_vel = self._velocity + accel * gap
            # towards the measured velocity where the vehicle follows: what the command
            # cannot see does not stay
            near = np.abs(self._position - position) < self.relax_offset
            relax = (velocity - ref_vel) * min(1.0, gap / self.relax_time)
            ref_vel = np.where(near, ref_vel + relax, ref_vel)
            # on an axis the vehicle does not keep up on, the reference waits at max_offset
            # ahead without also leading in velocity: a reference that ran on would be
            # wound up when the vehicle can follow again (PX4's take-off spool-up and climb
            # ramp), and PX4 would catch up with it and overshoot by as much
            low, high = position - self.max_offset, position + self.max_offset
            ref_vel = np.where(ref_pos > high, np.minimum(ref_vel, velocity), ref_vel)
            ref_vel = np.where(ref_pos < low, np.maximum(ref_vel, velocity), ref_vel)
            self._position = np.minimum(np.maximum(ref_pos, low), high)
            self._velocity = np.clip(ref_vel, velocity - self.max_lead,
                                     velocity + self.max_lead)
        return self._position.copy(), self._velocity.copy()


SetpointForm = AccelerationForm | FeedForwardForm
"""A form: ``send(link, accel, position, velocity, now)`` (ENU m/s^2, m, m/s; s; ``accel``
an array (3,) or three floats), and ``stop(link)``, a brake."""


def setpoint_form_for(flavour: str, frame: SwarmFrame) -> SetpointForm:
    """The form an autopilot of ``flavour`` (:mod:`swarm_bridge.link.modes`) follows."""
    return FeedForwardForm(frame) if flavour == modes.PX4 else AccelerationForm()
