"""Taking control of a vehicle, as each autopilot wants it (DESIGN section 5).

One object per autopilot, chosen once from the link's flavour
(:func:`take_control_for`), runs its sequence of :class:`Step` s; each
:meth:`TakeControl.advance` does one non-blocking step's worth of work (send a request,
look at its ack), so the agent's loop never waits:

- ArduPilot (:class:`ArduPilotTakeControl`): position fix, GUID_OPTIONS bits 4+5 (raw
  acceleration) set/checked through the parameter protocol, GUIDED, arm (see below),
  MAV_CMD_NAV_TAKEOFF (param7 = altitude above home), the climb. No setpoint is sent
  before the vehicle is at altitude (one would end Copter's take-off sub-mode).
- PX4 (:class:`Px4TakeControl`): position fix, acceleration setpoints streamed for
  ``agent.offboard_prestream`` (> 1 s), DO_SET_MODE OFFBOARD, arm, and the climb by the
  agent's own setpoints (PX4 takes off in OFFBOARD on an upward setpoint): one mode
  change, and the climb stays under the loop that flies the flock.

Arming is done the way a ground station does it: only once the autopilot reports ready
(:mod:`swarm_bridge.agent.readiness`: SYS_STATUS pre-arm bit, EKF_STATUS_REPORT, GPS fix),
at most every :data:`ARM_INTERVAL` s while it refuses with a reason that clears with
time, and until ``agent.arm_timeout`` (a firmware that boots next to its companion
computer refuses for its first 20-30 s). :attr:`TakeControl.reason` is the autopilot's
latest reason, for the status line and the failure message.

A vehicle already flying when the agent starts is taken over in the air: the sequence
ends after the mode (the arm step finds it armed), without take-off or climb.
A refusal raises the link's typed error (:class:`~swarm_bridge.link.CommandRejected`,
:class:`~swarm_bridge.link.CommandTimeout`); anything else that cannot complete raises
:class:`TakeControlError`. Altitudes: the swarm frame's ENU up (m).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.agent.readiness import not_ready, refusal_reason
from swarm_bridge.link import (
    CommandRejected,
    CommandTimeout,
    LinkError,
    PendingCommand,
    PendingParam,
)
from swarm_bridge.link import modes as link_modes
from swarm_bridge.link.interface import AutopilotLink

GUID_OPTIONS_RAW_ACCEL = 16 | 32
"""ArduPilot GUID_OPTIONS bits 4 and 5: do not stabilise position / velocity XY."""
STREAMS: tuple[tuple[int, float | None], ...] = (
    (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, None),  # None: agent.stream_rate
    (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
    (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),  # the boot clock: a reboot shows in it
)
"""(message id, rate in Hz) requested with SET_MESSAGE_INTERVAL when the sequence starts:
what the agent reads (the fix at ``agent.stream_rate`` for its control tick, the landed
state for take-off and landing, the readiness messages for arming, the boot clock), no
more: each message costs the vehicle its encoding and the agent its decoding."""
AUTOPILOT_DEFAULT = None
"""The rate of a stream set back to the autopilot's default for the link (interval 0)."""
IN_FLIGHT_STREAMS: tuple[tuple[int, float | None], ...] = (
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
)
"""(message id, rate in Hz, 0 off, or :data:`AUTOPILOT_DEFAULT`) requested once the
sequence is done: in the air the agent reads the landed state only for its published status and to
see a landing end (a second later at most), and the readiness messages not at all (they
are asked for again by the next sequence, after a reboot). Each flavour adds its own
(:attr:`TakeControl.IN_FLIGHT`): 7 of the 30 messages a second an ArduPilot vehicle
sent its agent."""
ARM_INTERVAL = 2.0
"""s between two arming attempts: a refused arm is tried again no sooner."""
TAKEOFF_GRACE = 5.0
"""s a refused or unanswered take-off waits for the vehicle to show it is climbing anyway
(2 s was too short in CI: through 30 % loss, at load, a vehicle that had climbed to its
altitude was given up for its retry's "already flying" refusal)."""
_RETRYABLE = (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_FAILED)
"""Arming refusals that clear as the autopilot gets ready (ArduPilot FAILED, PX4
TEMPORARILY_REJECTED); any other refusal ends the sequence."""


class Step(enum.Enum):
    """One step of taking control."""

    FIX = "waiting for a position fix"
    GUID_OPTIONS = "checking GUID_OPTIONS"
    PRESTREAM = "streaming setpoints before OFFBOARD"
    MODE = "switching mode"
    ARM = "arming"
    TAKEOFF = "commanding take-off"
    CLIMB = "climbing"
    DONE = "in control"


class TakeControlError(RuntimeError):
    """A step of taking control could not complete (no fix, no climb, mode not shown)."""


class TakeControl:
    """The common part of a take-control sequence; subclasses give the steps.

    Parameters
    ----------
    link:
        The session with the autopilot.
    config:
        The ``[agent]`` section (timeouts, GUID_OPTIONS policy, prestream time).
    altitude:
        The flight altitude (m, swarm ENU up).
    log:
        The agent's logger.
    """

    STEPS: tuple[Step, ...] = ()
    """The sequence, in order, ending with DONE."""
    STREAMING: frozenset[Step] = frozenset({Step.DONE})
    """Steps during which the agent streams its setpoints."""
    EXTRA_STREAMS: tuple[tuple[int, float], ...] = ()
    """Streams this autopilot is asked for beyond :data:`STREAMS`."""
    IN_FLIGHT: tuple[tuple[int, float | None], ...] = ()
    """Streams this autopilot is asked for beyond :data:`IN_FLIGHT_STREAMS` once done."""

    def __init__(self, link: AutopilotLink, config: AgentConfig, altitude: float,
                 log: AgentLog) -> None:
        self.link = link
        self.config = config
        self.altitude = altitude
        self._velocity: np.ndarray | None = None
        self.log = log
        self.step = self.STEPS[0]
        self.in_control = False
        """The vehicle reached GUIDED / OFFBOARD under this sequence."""
        self.airborne_start = False
        """The vehicle was already flying when the fix arrived."""
        self.arm_attempts = 0
        self.mode_attempts = 0
        self._since = 0.0
        self._started = False
        self._last_arm = -math.inf
        self._arm_refusal: LinkError | None = None
        self._pending: PendingCommand | PendingParam | None = None
        self._accepted: float | None = None  # s (UNIX): when the pending mode was accepted
        self._handlers: dict[Step, Callable[[float, np.ndarray | None], bool]] = {
            Step.FIX: self._fix, Step.MODE: self._mode, Step.ARM: self._arm,
            Step.CLIMB: self._climb,
        }
        self._streams = [link.request_interval(message_id,
                                               config.stream_rate if rate is None else rate)
                         for message_id, rate in STREAMS + self.EXTRA_STREAMS]

    @property
    def streaming(self) -> bool:
        """Whether the agent should send its setpoints at this step."""
        return self.step in self.STREAMING

    @property
    def climbing(self) -> bool:
        """The vehicle is armed and climbing to the flight altitude."""
        return self.step is Step.CLIMB

    @property
    def done(self) -> bool:
        """The vehicle is in the control mode, armed and at the flight altitude."""
        return self.step is Step.DONE

    @property
    def reason(self) -> str | None:
        """While arming: why the autopilot is not armed yet, in its own words when it gave
        them (the newest "PreArm:" / "Arm:" STATUSTEXT), else what it reports not ready."""
        if self.step is not Step.ARM:
            return None
        text = refusal_reason(self.link.statustext)
        if text is not None:
            return text
        missing = not_ready(self.link.health)
        return "; ".join(missing) if missing else None

    def advance(self, now: float, position: np.ndarray | None,
                velocity: np.ndarray | None = None) -> Step:
        """Do one step's worth of work; return the step now current. Never blocks.

        ``now`` is UNIX time (s); ``position`` the agent's own ENU position (m), or None
        before a plausible fix; ``velocity`` its ENU velocity (m/s), if known: the climb
        ends only once its vertical part is below ``agent.takeoff_settle_speed``.

        Raises
        ------
        swarm_bridge.link.LinkError
            A request of the current step was refused or timed out.
        TakeControlError
            The current step cannot complete.
        """
        self._drain_streams()
        self._velocity = velocity
        if self.step is Step.DONE:
            return self.step
        if not self._started:
            self._started = True
            self._since = now
        if self._handlers[self.step](now, position):
            self._goto(self._next(), now)
        return self.step

    # ---------------------------------------------------------------- sequencing
    def _next(self) -> Step:
        if self.step is Step.ARM and self.airborne_start:
            return Step.DONE
        return self.STEPS[self.STEPS.index(self.step) + 1]

    def _goto(self, step: Step, now: float) -> None:
        self.step = step
        self._since = now
        self._pending = None
        self._accepted = None
        if step is Step.DONE:
            self._in_flight()

    def _in_flight(self) -> None:
        """Ask for the in-flight streams (:data:`IN_FLIGHT_STREAMS`, :attr:`IN_FLIGHT`).
        Nothing waits for the answers: a stream the autopilot does not change stays at its
        take-off rate, which costs only the messages."""
        for message_id, rate in IN_FLIGHT_STREAMS + self.IN_FLIGHT:
            self.link.request_interval(message_id, rate)

    def _drain_streams(self) -> None:
        for stream in [s for s in self._streams if s.done]:
            self._streams.remove(stream)
            if stream.error is not None:
                message = mavlink.mavlink_map.get(int(stream.params[0]))
                self.log.warning("no %s stream: %s", message.msgname if message else "?",
                                 stream.error)

    def _answer(self) -> PendingCommand | PendingParam | None:
        """The pending request once answered (its error raised), None while waiting."""
        pending = self._pending
        if pending is None or not pending.done:
            return None
        pending.check()
        return pending

    # ---------------------------------------------------------------- common steps
    def _fix(self, now: float, position: np.ndarray | None) -> bool:
        link = self.link
        if position is not None and link.fix_age() < self.config.max_age:
            if link.armed and link.airborne:
                self.log.info("the vehicle is already flying: taking control in the air")
                self.airborne_start = True
            return True
        if now - self._since > self.config.connect_timeout:
            raise TakeControlError(f"no valid GLOBAL_POSITION_INT (position fix) within "
                                   f"{self.config.connect_timeout:g} s")
        return False

    def _mode(self, now: float, position: np.ndarray | None) -> bool:
        """Ask for GUIDED / OFFBOARD until a heartbeat shows it. An accepted mode that no
        heartbeat shows within ``agent.heartbeat_timeout`` is asked for again, up to
        ``agent.command_retries`` times: through a lossy link the heartbeats that showed it
        may all have been lost, or a reordered older one heard last, and an autopilot
        that accepted may have left the mode again (PX4 on an offboard-signal loss)."""
        link = self.link
        name = link_modes.control_mode_name(link.flavour)
        if self._pending is None:
            if link.in_control_mode:
                self.in_control = True
                return True
            self.mode_attempts += 1
            self.log.info("switching to %s (attempt %d)", name, self.mode_attempts)
            self._pending = link.set_mode(name)
            return False
        if self._answer() is None:
            return False
        if link.in_control_mode:
            self.in_control = True
            self.log.info("in %s", name)
            return True
        if self._accepted is None:
            self._accepted = now
        cfg = self.config
        if now - self._accepted <= cfg.heartbeat_timeout:
            return False
        if self.mode_attempts > cfg.command_retries:
            raise TakeControlError(f"{name} accepted but the heartbeat still shows {link.mode} "
                                   f"({self.mode_attempts} attempt(s))")
        self.log.warning("%s accepted but the heartbeat still shows %s after %g s: asking "
                         "again", name, link.mode, cfg.heartbeat_timeout)
        self._pending = None
        self._accepted = None
        return False

    def _arm(self, now: float, position: np.ndarray | None) -> bool:
        """Arm once the autopilot reports ready; a refusal that clears with time is tried
        again after :data:`ARM_INTERVAL`, until ``agent.arm_timeout``."""
        link = self.link
        pending = self._pending
        if pending is not None:
            if not pending.done:
                return False
            if pending.ok:
                self.log.info("armed after %d attempt(s)", self.arm_attempts)
                return True
            # a timeout is retried too: on a lossy link the command or its ack was lost
            if getattr(pending.error, "result", None) not in _RETRYABLE \
                    and not isinstance(pending.error, CommandTimeout):
                pending.check()
            self._arm_refusal = pending.error
            self._pending = None
            self.log.every("arm", 10.0, "%s (%s); trying again every %g s", pending.error,
                           self.reason or "no reason given", ARM_INTERVAL)
        if link.armed:
            return True
        timeout = self.config.arm_timeout
        if now - self._since > timeout:
            raise self._arm_failure(timeout)
        if now - self._last_arm < ARM_INTERVAL:
            return False
        missing = not_ready(link.health)
        if missing:
            self.log.every("ready", 10.0, "waiting for the autopilot to be ready to arm: %s",
                           "; ".join(missing))
            return False
        self._last_arm = now
        self.arm_attempts += 1
        self.log.info("arming (attempt %d)", self.arm_attempts)
        self._pending = link.arm()
        return False

    def _arm_failure(self, timeout: float) -> LinkError | TakeControlError:
        """The error that ends arming after ``timeout`` s: the last refusal with the
        autopilot's reason, or what it reported not ready if it never was."""
        reason = self.reason or "no reason given"
        refusal = self._arm_refusal
        if isinstance(refusal, CommandRejected):
            return CommandRejected(refusal.command, refusal.result, refusal.sysid,
                                   f"{reason}; {self.arm_attempts} attempts in {timeout:g} s")
        return TakeControlError(f"not ready to arm within {timeout:g} s: {reason}")

    def _climb(self, now: float, position: np.ndarray | None) -> bool:
        if position is None:
            return False
        settled = (self._velocity is None
                   or abs(self._velocity[2]) < self.config.takeoff_settle_speed)
        if position[2] >= self.altitude - self.config.takeoff_tolerance and settled:
            return True
        if now - self._since > self.config.takeoff_timeout:
            raise TakeControlError(f"take-off: {position[2]:.1f} m after "
                                   f"{self.config.takeoff_timeout:g} s "
                                   f"(target {self.altitude:g} m)")
        return False


class ArduPilotTakeControl(TakeControl):
    """ArduPilot Copter: GUID_OPTIONS, GUIDED, arm, MAV_CMD_NAV_TAKEOFF, climb."""

    STEPS = (Step.FIX, Step.GUID_OPTIONS, Step.MODE, Step.ARM, Step.TAKEOFF, Step.CLIMB,
             Step.DONE)
    STREAMING = frozenset({Step.DONE})
    EXTRA_STREAMS = ((mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0),)
    IN_FLIGHT = tuple((message_id, AUTOPILOT_DEFAULT) for message_id in (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
        mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT))
    """The readiness messages back to Copter's defaults (interval 0): the rates of their
    groups on the link (SRx_EXT_STAT, SRx_EXTRA3), 0 unless a user set them, as Copter
    streams nothing but HEARTBEAT until asked."""

    def __init__(self, link: AutopilotLink, config: AgentConfig, altitude: float,
                 log: AgentLog) -> None:
        super().__init__(link, config, altitude, log)
        self._handlers[Step.GUID_OPTIONS] = self._guid_options
        self._handlers[Step.TAKEOFF] = self._takeoff
        self._refused_at: float | None = None  # UNIX s the take-off's refusal came

    def _guid_options(self, now: float, position: np.ndarray | None) -> bool:
        policy = self.config.guid_options
        if policy == "ignore":
            self.log.info("GUID_OPTIONS not checked (agent.guid_options = ignore)")
            return True
        pending = self._pending
        if pending is None:
            self._pending = self.link.param_read("GUID_OPTIONS")
            return False
        if not pending.done:
            return False
        if pending.error is not None:
            self.log.warning("%s: cannot verify raw acceleration; ArduPilot may integrate the "
                             "acceleration into position/velocity targets", pending.error)
            return True
        assert isinstance(pending, PendingParam)
        value = int(pending.value or 0)
        if pending.set_value is not None:
            self.log.info("GUID_OPTIONS set to %d (bits 4+5: raw acceleration)", value)
        elif value & GUID_OPTIONS_RAW_ACCEL == GUID_OPTIONS_RAW_ACCEL:
            self.log.info("GUID_OPTIONS = %d: bits 4+5 already set (raw acceleration)", value)
        elif policy == "set":
            self.log.info("GUID_OPTIONS = %d lacks bits 4+5: setting %d", value,
                          value | GUID_OPTIONS_RAW_ACCEL)
            self._pending = self.link.param_set("GUID_OPTIONS", value | GUID_OPTIONS_RAW_ACCEL,
                                                mavlink.MAV_PARAM_TYPE_INT32)
            return False
        else:
            self.log.warning("GUID_OPTIONS = %d lacks bits 4+5 (agent.guid_options = check): "
                             "ArduPilot will integrate accelerations into its position and "
                             "velocity targets", value)
        return True

    def _takeoff(self, now: float, position: np.ndarray | None) -> bool:
        if self._pending is None:
            fix = self.link.fix
            z = 0.0 if position is None else float(position[2])
            relative = max(1.0, self.altitude - z + (0.0 if fix is None else fix.relative_alt))
            self.log.info("take-off to %.1f m above home (%.1f m in the swarm frame)",
                          relative, self.altitude)
            self._pending = self.link.takeoff(relative)
            self._refused_at = None
            return False
        pending = self._pending
        if not pending.done:
            return False
        if pending.ok:
            return True
        # on a lossy link the first attempt may have gone through with its ack lost: the
        # retry is then refused ("already flying") or unanswered while the vehicle climbs
        if self.link.airborne:
            self.log.warning("%s, but the vehicle is climbing: an earlier attempt went "
                             "through", pending.error)
            return True
        if self._refused_at is None:
            self._refused_at = now
        if now - self._refused_at > TAKEOFF_GRACE:
            pending.check()
        return False


class Px4TakeControl(TakeControl):
    """PX4: setpoints streamed first, OFFBOARD, arm, the climb on the agent's setpoints."""

    STEPS = (Step.FIX, Step.PRESTREAM, Step.MODE, Step.ARM, Step.CLIMB, Step.DONE)
    STREAMING = frozenset({Step.PRESTREAM, Step.MODE, Step.ARM, Step.CLIMB, Step.DONE})
    EXTRA_STREAMS = tuple((message_id, 0.0) for message_id in (
        mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_VFR_HUD,
        mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED))
    """Off (rate 0: interval -1) on the agent's link: PX4's onboard mode streams them by
    default (ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50, LOCAL_POSITION_NED 30, VFR_HUD 10,
    POSITION_TARGET_LOCAL_NED 10: about 200 of its 270 messages/s), and the agent reads
    none of them. PX4 sets intervals per MAVLink instance: other links keep theirs."""
    IN_FLIGHT = ((mavlink.MAVLINK_MSG_ID_SYS_STATUS, 0.0),
                 (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 0.0))
    """The readiness messages off, not back to their defaults: the onboard mode's are
    higher than the take-off's 1 Hz (SYS_STATUS 5 Hz, GPS_RAW_INT with every GPS fix)."""

    def __init__(self, link: AutopilotLink, config: AgentConfig, altitude: float,
                 log: AgentLog) -> None:
        super().__init__(link, config, altitude, log)
        self._handlers[Step.PRESTREAM] = self._prestream
        self._announced = False

    def _prestream(self, now: float, position: np.ndarray | None) -> bool:
        if not self._announced:
            self._announced = True
            self.log.info("streaming setpoints %.1f s before OFFBOARD",
                          self.config.offboard_prestream)
        return now - self._since >= self.config.offboard_prestream


def take_control_for(link: AutopilotLink, config: AgentConfig, altitude: float,
                     log: AgentLog) -> TakeControl:
    """The take-control sequence for the link's autopilot flavour.

    Raises
    ------
    TakeControlError
        If the autopilot is neither ArduPilot nor PX4.
    """
    sequences: dict[str, type[TakeControl]] = {link_modes.ARDUPILOT: ArduPilotTakeControl,
                                                link_modes.PX4: Px4TakeControl}
    if link.flavour not in sequences:
        raise TakeControlError(f"autopilot {link.autopilot} is neither ArduPilot (3) "
                               f"nor PX4 (12)")
    return sequences[link.flavour](link, config, altitude, log)
