"""The flock agent: one vehicle's lifecycle and control loop (DESIGN sections 2, 3, 5).

An :class:`Agent` owns a :class:`~swarm_bridge.link.MavlinkLink` to its autopilot and a
:class:`~swarm_bridge.share.bus.Member` on a shared :class:`~swarm_bridge.share.bus.SwarmBus`.
:meth:`Agent.step` never blocks: it drains MAVLink, advances the lifecycle (pending
command acks with their timeouts and retries, no sleeps) and runs a control tick when
one is due. :func:`run_agents` is the one loop that steps one or many hosted agents at
``agent.rate``.

Lifecycle (:class:`AgentPhase`)::

    CONNECTING -> CONFIGURING -> TAKING_OFF -> READY --start--> FLOCKING <--> HOLDING
                                                  \\------------- land ------> LANDING -> DONE
    any commanding phase -- vehicle leaves GUIDED/OFFBOARD or is disarmed --> PILOT
    a refused or timed-out step of taking control --> FAILED

``start`` is the swarm command, or ``agent.start = immediately``; an agent that becomes
READY after the command was sent (a late joiner) starts when a fresh neighbour's state
says it is flocking.

Taking control, as each autopilot wants it (DESIGN section 5):

- ArduPilot: GUID_OPTIONS bits 4+5 (raw acceleration) set/checked through the parameter
  protocol, GUIDED, arm, MAV_CMD_NAV_TAKEOFF (param7 = altitude above home). No setpoint
  is sent during the take-off (it would end Copter's take-off sub-mode).
- PX4: acceleration setpoints streamed at the control rate for ``offboard_prestream``
  (> 1 s) first, then DO_SET_MODE OFFBOARD, arm, and the climb by the agent's own
  setpoints (PX4 takes off in OFFBOARD on an upward setpoint). One mode change, and the
  climb stays under the same loop that flies the flock.

Frames: the swarm ENU frame from GLOBAL_POSITION_INT (never LOCAL_POSITION_NED, whose
origin is each autopilot's own); setpoints rotated to NED. Times: UNIX epoch seconds.
"""

from __future__ import annotations

import enum
import itertools
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.control import full_accel, hold_command, horizontal_command, law_with_goal
from swarm_bridge.config import Config
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.frames import ENU_TO_NED, NED_TO_ENU, SwarmFrame
from swarm_bridge.link import LinkError, MavlinkLink, PendingCommand, PendingParam
from swarm_bridge.link import modes as link_modes
from swarm_bridge.share.bus import Member, SwarmBus
from swarm_bridge.share.codec import MODE_LENGTH, Flavour, StateRecord, StatusFlags
from swarm_bridge.share.neighbours import Neighbours, NeighbourTable

log = logging.getLogger("swarm_bridge.agent")

GUID_OPTIONS_RAW_ACCEL = 16 | 32
"""ArduPilot GUID_OPTIONS bits 4 and 5: do not stabilise position / velocity XY."""
STREAMS: tuple[tuple[int, float | None], ...] = (
    (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, None),  # None: agent.stream_rate
    (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0),
    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0),
)
_MAX_POSITION = 1.0e6  # m; a larger own position is implausible telemetry
_MAX_SPEED = 200.0  # m/s
_RETRYABLE = (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_FAILED)
_SAMPLES = 200_000
_GOLDEN = 0.6180339887498949  # spreads the tick phases of agents hosted in one process
_instances = itertools.count()


class AgentPhase(enum.Enum):
    """Where the agent is in its lifecycle (see the module docstring)."""

    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    TAKING_OFF = "taking_off"
    READY = "ready"
    FLOCKING = "flocking"
    HOLDING = "holding"
    LANDING = "landing"
    PILOT = "pilot"
    DONE = "done"
    FAILED = "failed"


COMMANDING = frozenset({AgentPhase.TAKING_OFF, AgentPhase.READY, AgentPhase.FLOCKING,
                        AgentPhase.HOLDING})
TERMINAL = frozenset({AgentPhase.DONE, AgentPhase.FAILED})


@dataclass
class AgentStats:
    """Counters and samples of one agent.

    ``lateness`` holds each tick's delay after its deadline (s); ``neighbour_ages`` the
    age (s) of every neighbour state used at decision time. Both keep the last 200,000.
    """

    ticks: int = 0
    late_ticks: int = 0
    missed_ticks: int = 0
    lateness: deque[float] = field(default_factory=lambda: deque(maxlen=_SAMPLES))
    neighbour_ages: deque[float] = field(default_factory=lambda: deque(maxlen=_SAMPLES))
    setpoints_sent: int = 0
    setpoints_skipped: int = 0
    neighbours_dropped: int = 0
    published: int = 0
    stale_own: int = 0
    impostor_states: int = 0
    """States on this agent's own key that it did not publish (a duplicate sysid)."""
    commands: int = 0
    errors: int = 0

    def percentile(self, name: str, q: float) -> float | None:
        """The q-th percentile (0..100) of ``lateness`` or ``neighbour_ages`` (None if empty)."""
        data = getattr(self, name)
        return float(np.percentile(np.fromiter(data, float), q)) if data else None

    def summary(self) -> dict[str, Any]:
        """Counters and p50/p99 of the samples, JSON-ready."""
        return {
            "ticks": self.ticks, "late_ticks": self.late_ticks,
            "missed_ticks": self.missed_ticks,
            "on_time": (1.0 - self.late_ticks / self.ticks) if self.ticks else None,
            "lateness_p50": self.percentile("lateness", 50),
            "lateness_p99": self.percentile("lateness", 99),
            "age_p50": self.percentile("neighbour_ages", 50),
            "age_p99": self.percentile("neighbour_ages", 99),
            "setpoints_sent": self.setpoints_sent, "setpoints_skipped": self.setpoints_skipped,
            "neighbours_dropped": self.neighbours_dropped, "published": self.published,
            "stale_own": self.stale_own, "impostor_states": self.impostor_states,
            "commands": self.commands, "errors": self.errors,
        }


class _Prefix(logging.LoggerAdapter):
    def process(self, msg: Any, kwargs: Any) -> tuple[Any, Any]:
        return f"[{self.extra['agent'].name}] {msg}", kwargs


class Agent:
    """One flock agent flying one vehicle; see the module docstring.

    Parameters
    ----------
    config:
        The validated configuration (``[agent]``, ``[flock]``, ``[swarm]``).
    connection:
        A pymavlink connection string to the autopilot.
    bus:
        The process's :class:`SwarmBus` (shared by every hosted agent).
    sysid:
        The vehicle's sysid to fly; default ``agent.sysid``, and 0 there takes the first
        autopilot heard. It is also the agent's swarm identity.

    Raises
    ------
    swarm_bridge.link.ConnectError
        If the connection string cannot be opened.
    """

    def __init__(self, config: Config, connection: str, bus: SwarmBus, *,
                 sysid: int | None = None) -> None:
        self.config = config
        self.acfg = config.agent
        self.connection = connection
        self.bus = bus
        self.stats = AgentStats()
        self.phase = AgentPhase.CONNECTING
        self.failure: str | None = None
        self.log = _Prefix(log, {"agent": self})
        want = sysid if sysid else (self.acfg.sysid or None)
        self.link = MavlinkLink(connection, sysid=want,
                                command_timeout=self.acfg.command_timeout,
                                command_retries=self.acfg.command_retries,
                                heartbeat_timeout=self.acfg.heartbeat_timeout)
        self.frame = SwarmFrame.from_origin(config.swarm.origin)
        self.dim = config.swarm.dim
        self.law = FlockLaw.from_sections(config.flock, self.dim, safety=config.safety,
                                          olfati_saber=config.olfati_saber,
                                          spaced=config.spaced)
        self.period = 1.0 / self.acfg.rate
        self.altitude = config.swarm.altitude
        self.member: Member | None = None
        self.table: NeighbourTable | None = None
        self.sysid: int | None = None
        self._cursor = bus.command_cursor()
        self._seq = 0
        self._published: deque[tuple[int, float]] = deque(maxlen=64)  # (seq, time) sent
        self._next_tick: float | None = None
        self._join_check = 0.0  # s (UNIX): when a READY agent next looks for a flying flock
        self._phase_offset = (next(_instances) * _GOLDEN) % 1.0 * self.period
        self._started = time.time()
        self._stage = ""
        self._stage_since = 0.0
        self._pending: PendingCommand | PendingParam | None = None
        self._streams: list[PendingCommand] = []
        self._in_control = False
        self._commanding = False
        self._start_requested = self.acfg.start == "immediately"
        self._hold_law: FlockLaw | None = None
        self._prestream_since: float | None = None
        self._takeoff_since = 0.0
        self._airborne_start = False
        self._seen_armed = False
        self._land_fallback = False
        self._exit_fallbacks: list[str] = []
        self._exit: list[PendingCommand] = []
        self._exit_mode = ""
        self._last_warn: dict[str, float] = {}
        self._shut = False
        self.position: np.ndarray | None = None  # ENU m, last own fix
        self.velocity: np.ndarray | None = None  # ENU m/s
        self.neighbours: Neighbours | None = None

    # ---------------------------------------------------------------- properties
    @property
    def name(self) -> str:
        return f"agent {self.sysid}" if self.sysid else f"agent {self.connection}"

    @property
    def next_deadline(self) -> float:
        """UNIX time (s) of the next control tick."""
        return self._next_tick if self._next_tick is not None else time.time()

    @property
    def finished(self) -> bool:
        return self.phase in TERMINAL

    def status(self) -> str:
        """A one-line status: phase, mode, position, neighbours, ticks."""
        pos = ("-" if self.position is None else
               "({:.1f}, {:.1f}, {:.1f})".format(*self.position))
        q = 0 if self.neighbours is None else len(self.neighbours)
        s = self.stats
        return (f"{self.name} {self.phase.value} mode={self.link.mode or '-'} "
                f"armed={int(self.link.armed)} pos={pos} neighbours={q} ticks={s.ticks} "
                f"late={s.late_ticks} setpoints={s.setpoints_sent} skipped={s.setpoints_skipped}")

    # ---------------------------------------------------------------- the step
    def step(self, now: float | None = None) -> None:
        """Drain MAVLink, advance the lifecycle, run a control tick when due. Never blocks.

        ``now`` is UNIX time in seconds (default ``time.time()``). Never raises: an
        unexpected error is logged and counted, and the agent goes on.
        """
        if self._shut:
            return
        now = time.time() if now is None else now
        try:
            self.link.poll()
            self._check_pilot()
            self._read_commands()
            self._advance(now)
            self._schedule(now)
        except Exception:  # the loop must survive a bug; it is logged with its traceback
            self.stats.errors += 1
            self.log.exception("unexpected error in step (phase %s)", self.phase.value)

    def _schedule(self, now: float) -> None:
        if self._next_tick is None:  # hosted agents tick at spread phases, not in a burst
            self._next_tick = now + self._phase_offset
        if self._next_tick - now > 2.0 * self.period:  # the clock stepped back
            self._next_tick = now
        if now < self._next_tick:
            return
        lateness = now - self._next_tick
        self.stats.ticks += 1
        self.stats.lateness.append(lateness)
        if lateness > 0.5 * self.period:
            self.stats.late_ticks += 1
        self._tick(now)
        self._next_tick += self.period
        if now >= self._next_tick:
            missed = int((now - self._next_tick) // self.period) + 1
            self.stats.missed_ticks += missed
            self._next_tick += missed * self.period

    def _set_phase(self, phase: AgentPhase, why: str) -> None:
        if phase is self.phase:
            return
        self.log.info("%s -> %s: %s", self.phase.value, phase.value, why)
        self.phase = phase
        if phase in (AgentPhase.READY, AgentPhase.HOLDING) and self.position is not None:
            self._latch_hold(self.position)

    def _latch_hold(self, position: np.ndarray) -> None:
        point = np.array(position[: self.dim], dtype=float)
        if self.dim == 3 and self.phase in (AgentPhase.CONFIGURING, AgentPhase.TAKING_OFF):
            point[2] = self.altitude
        self._hold_law = law_with_goal(self.law, point)

    def _warn(self, key: str, fmt: str, *args: Any, every: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._last_warn.get(key, -math.inf) >= every:
            self._last_warn[key] = now
            self.log.warning(fmt, *args)

    def _fail(self, why: str) -> None:
        self.failure = why
        self.log.error("failed to take control: %s", why)
        self._commanding = False
        self._set_phase(AgentPhase.FAILED, why)
        if self.link.armed and not self._exit:
            self._begin_exit("the agent failed")

    # ---------------------------------------------------------------- pilot take-over
    def _check_pilot(self) -> None:
        """Once in GUIDED/OFFBOARD, any other mode (or a disarm) means someone else flies."""
        if not self._in_control or self.phase not in COMMANDING | {AgentPhase.CONFIGURING}:
            return
        link = self.link
        if link.armed:
            self._seen_armed = True
        if not link.in_control_mode:
            self._take_over(f"the vehicle left {link_modes.control_mode_name(link.flavour)} "
                            f"(now {link.mode}): a pilot, GCS or failsafe has it")
        elif self._seen_armed and not link.armed:
            self._take_over("the vehicle was disarmed by someone else")

    def _take_over(self, why: str) -> None:
        self._commanding = False
        self._in_control = False
        self.log.warning("stopping all commands: %s", why)
        self._set_phase(AgentPhase.PILOT, why)

    # ---------------------------------------------------------------- swarm commands
    def _read_commands(self) -> None:
        commands, self._cursor = self.bus.commands_since(self._cursor)
        for cmd in commands:
            self.stats.commands += 1
            self._on_command(cmd.kind, cmd.target)

    def _on_command(self, kind: str, target: tuple[float, float] | None) -> None:
        phase = self.phase
        self.log.info("swarm command %s%s in phase %s", kind,
                      "" if target is None else f" {target}", phase.value)
        if kind == "goto" and target is not None:
            point = np.array([target[0], target[1]] + ([self.altitude] if self.dim == 3 else []))
            self.law = law_with_goal(self.law, point)
            return
        if phase in (AgentPhase.PILOT, AgentPhase.DONE, AgentPhase.FAILED, AgentPhase.LANDING):
            self.log.info("ignoring %s: phase %s", kind, phase.value)
            return
        if kind == "start":
            if phase in (AgentPhase.READY, AgentPhase.HOLDING):
                self._set_phase(AgentPhase.FLOCKING, "swarm command start")
            else:
                self._start_requested = True
        elif kind == "hold":
            self._start_requested = False
            if phase in (AgentPhase.READY, AgentPhase.FLOCKING):
                self._set_phase(AgentPhase.HOLDING, "swarm command hold")
        elif kind == "land":
            self._start_requested = False
            if self.link.armed:
                self._begin_landing("swarm command land")
            else:
                self._commanding = False
                self._set_phase(AgentPhase.DONE, "swarm command land on the ground")

    # ---------------------------------------------------------------- lifecycle
    def _advance(self, now: float) -> None:
        phase = self.phase
        if phase is AgentPhase.CONNECTING:
            self._connecting(now)
        elif phase is AgentPhase.CONFIGURING:
            self._configuring(now)
        elif phase is AgentPhase.TAKING_OFF:
            self._taking_off(now)
        elif phase is AgentPhase.READY:
            if self._start_requested:
                self._start_requested = False
                self._set_phase(AgentPhase.FLOCKING, "start (" + (
                    "agent.start = immediately" if self.acfg.start == "immediately"
                    else "swarm command received earlier") + ")")
            elif now >= self._join_check and (flocking := self._flocking_neighbours(now)):
                self._set_phase(AgentPhase.FLOCKING,
                                f"joining a flock already flying (sysids {flocking} flocking)")
        elif phase is AgentPhase.LANDING:
            self._landing()
        if self._commanding and not self.link.connected:
            self._warn("link", "no autopilot heartbeat for %.1f s on %s",
                       self.acfg.heartbeat_timeout, self.connection)

    def _flocking_neighbours(self, now: float) -> list[int]:
        """Sysids of fresh neighbours that say they are flocking: a late joiner that missed
        the ``start`` command joins them (the command is not repeated for it). Looked at
        once per control period, not at every step."""
        self._join_check = now + self.period
        return sorted(sysid for sysid, got in self.bus.latest().items()
                      if sysid != self.sysid and StatusFlags.FLOCKING in got.record.flags
                      and now - got.record.time < self.acfg.max_age)

    def _connecting(self, now: float) -> None:
        link = self.link
        if link.sysid is None:
            if now - self._started > self.acfg.connect_timeout:
                self._fail(f"no autopilot heartbeat on {self.connection} within "
                           f"{self.acfg.connect_timeout:g} s")
            return
        self.sysid = int(link.sysid)
        if link.flavour == link_modes.UNKNOWN:
            self._fail(f"autopilot {link.autopilot} is neither ArduPilot (3) nor PX4 (12)")
            return
        self.log.info("connected: %s, mode %s, %s", link.flavour, link.mode,
                      "armed" if link.armed else "disarmed")
        self.table = NeighbourTable(self.sysid, self.acfg.max_age, self.acfg.max_extrapolation)
        try:
            self.member = self.bus.member(self.sysid)
        except (ValueError, RuntimeError) as exc:
            self._fail(f"cannot join swarm {self.bus.swarm} as {self.sysid}: {exc}")
            return
        for message_id, rate in STREAMS:
            self._streams.append(link.request_interval(
                message_id, self.acfg.stream_rate if rate is None else rate))
        self._set_phase(AgentPhase.CONFIGURING, "autopilot heartbeat received")
        self._goto_stage("fix", now)

    def _goto_stage(self, stage: str, now: float) -> None:
        self._stage = stage
        self._stage_since = now
        self._pending = None

    def _pending_result(self) -> bool | None:
        """True if the pending request succeeded, False if it failed, None while waiting."""
        pending = self._pending
        if pending is None or not pending.done:
            return None
        return pending.error is None

    def _configuring(self, now: float) -> None:
        link = self.link
        for stream in [s for s in self._streams if s.done]:
            self._streams.remove(stream)
            if stream.error is not None:
                self.log.warning("stream request: %s", stream.error)
        stage = self._stage
        if stage == "fix":
            if self.position is not None and self.link.fix_age() < self.acfg.max_age:
                if link.armed and link.airborne:
                    self.log.info("the vehicle is already flying: taking control in the air")
                    self._airborne_start = True
                if link.flavour == link_modes.ARDUPILOT:
                    self._goto_stage("guid_options", now)
                else:
                    self._goto_stage("prestream", now)
                    self._commanding = True
                    self._prestream_since = None
            elif now - self._stage_since > self.acfg.connect_timeout:
                self._fail(f"no valid GLOBAL_POSITION_INT (position fix) within "
                           f"{self.acfg.connect_timeout:g} s")
        elif stage == "guid_options":
            self._guid_options(now)
        elif stage == "mode":
            self._mode_stage(now)
        elif stage == "arm":
            self._arm_stage(now)
        elif stage == "takeoff":
            ok = self._pending_result()
            if ok is None:
                if self._pending is None:
                    rel = self._takeoff_relative_alt()
                    self.log.info("take-off to %.1f m above home (%.1f m in the swarm frame)",
                                  rel, self.altitude)
                    self._pending = link.takeoff(rel)
                return
            if not ok:
                self._fail(str(self._pending.error))  # type: ignore[union-attr]
                return
            self._begin_climb(now)
        elif stage == "prestream":
            if self._prestream_since is None:
                return
            if now - self._prestream_since >= self.acfg.offboard_prestream:
                self._goto_stage("mode", now)

    def _guid_options(self, now: float) -> None:
        policy = self.acfg.guid_options
        if policy == "ignore":
            self.log.info("GUID_OPTIONS not checked (agent.guid_options = ignore)")
            self._goto_stage("mode", now)
            return
        pending = self._pending
        if pending is None:
            self._pending = self.link.param_read("GUID_OPTIONS")
            return
        if not pending.done:
            return
        if pending.error is not None:
            self.log.warning("%s: cannot verify raw acceleration; ArduPilot may integrate the "
                             "acceleration into position/velocity targets", pending.error)
            self._goto_stage("mode", now)
            return
        assert isinstance(pending, PendingParam)
        value = int(pending.value or 0)
        if pending.set_value is not None:
            self.log.info("GUID_OPTIONS set to %d (bits 4+5: raw acceleration)", value)
            self._goto_stage("mode", now)
        elif value & GUID_OPTIONS_RAW_ACCEL == GUID_OPTIONS_RAW_ACCEL:
            self.log.info("GUID_OPTIONS = %d: bits 4+5 already set (raw acceleration)", value)
            self._goto_stage("mode", now)
        elif policy == "set":
            self.log.info("GUID_OPTIONS = %d lacks bits 4+5: setting %d", value,
                          value | GUID_OPTIONS_RAW_ACCEL)
            self._pending = self.link.param_set("GUID_OPTIONS", value | GUID_OPTIONS_RAW_ACCEL,
                                                mavlink.MAV_PARAM_TYPE_INT32)
        else:
            self.log.warning("GUID_OPTIONS = %d lacks bits 4+5 (agent.guid_options = check): "
                             "ArduPilot will integrate accelerations into its position and "
                             "velocity targets", value)
            self._goto_stage("mode", now)

    def _mode_stage(self, now: float) -> None:
        link = self.link
        name = link_modes.control_mode_name(link.flavour)
        if self._pending is None:
            if link.in_control_mode:
                self._in_control = True
                self._goto_stage("arm", now)
                return
            self.log.info("switching to %s", name)
            self._pending = link.set_mode(name)
            return
        ok = self._pending_result()
        if ok is None:
            return
        if not ok:
            self._fail(str(self._pending.error))
            return
        if link.in_control_mode:
            self._in_control = True
            self.log.info("in %s", name)
            self._goto_stage("arm", now)
        elif now - self._stage_since > self.acfg.command_timeout * (self.acfg.command_retries + 1):
            self._fail(f"{name} accepted but the heartbeat still shows {link.mode}")

    def _arm_stage(self, now: float) -> None:
        link = self.link
        if self._pending is None:
            if link.armed:
                self._after_armed(now)
                return
            self.log.info("arming")
            self._pending = link.arm()
            return
        ok = self._pending_result()
        if ok is None:
            return
        if ok:
            self.log.info("armed")
            self._after_armed(now)
            return
        error = self._pending.error
        result = getattr(error, "result", None)
        if result in _RETRYABLE and now - self._stage_since < self.acfg.connect_timeout:
            self._warn("arm", "%s; retrying", error, every=2.0)
            self._pending = link.arm()
            return
        self._fail(str(error))

    def _after_armed(self, now: float) -> None:
        if self._airborne_start:
            self._airborne_start = False
            self._commanding = True
            self._set_phase(AgentPhase.READY, "in control in the air")
            return
        if self.link.flavour == link_modes.ARDUPILOT:
            self._goto_stage("takeoff", now)
        else:
            self._begin_climb(now)

    def _takeoff_relative_alt(self) -> float:
        fix = self.link.fix
        z = 0.0 if self.position is None else float(self.position[2])
        rel = 0.0 if fix is None else fix.relative_alt
        return max(1.0, self.altitude - z + rel)

    def _begin_climb(self, now: float) -> None:
        self._takeoff_since = now
        self._set_phase(AgentPhase.TAKING_OFF, f"climbing to {self.altitude:g} m")
        self._commanding = self.link.flavour == link_modes.PX4

    def _taking_off(self, now: float) -> None:
        if self.position is None:
            return
        if self.position[2] >= self.altitude - self.acfg.takeoff_tolerance:
            self._commanding = True
            self._set_phase(AgentPhase.READY, f"airborne at {self.position[2]:.1f} m")
            if self._start_requested:
                self._start_requested = False
                self._set_phase(AgentPhase.FLOCKING, "start")
        elif now - self._takeoff_since > self.acfg.takeoff_timeout:
            self._fail(f"take-off: {self.position[2]:.1f} m after {self.acfg.takeoff_timeout:g} s"
                       f" (target {self.altitude:g} m)")

    def _begin_landing(self, why: str) -> None:
        self._commanding = False
        self._in_control = False
        self._set_phase(AgentPhase.LANDING, why)
        self._pending = self.link.set_mode("LAND")
        self._land_fallback = False

    def _landing(self) -> None:
        link = self.link
        if self._pending_result() is False:
            error = self._pending.error  # type: ignore[union-attr]
            if not self._land_fallback:
                self.log.warning("%s; trying MAV_CMD_NAV_LAND", error)
                self._land_fallback = True
                self._pending = link.land()
            else:
                self._warn("land", "%s: the vehicle did not accept LAND", error)
        if not link.armed:
            self._set_phase(AgentPhase.DONE, "landed and disarmed")

    # ---------------------------------------------------------------- control tick
    def _own_state(self, now: float) -> bool:
        link = self.link
        fix = link.fix
        if fix is None or link.fix_time is None:
            return False
        position = self.frame.to_enu(fix.lat, fix.lon, fix.alt)
        velocity = NED_TO_ENU @ fix.velocity_ned
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))
                and np.all(np.abs(position) < _MAX_POSITION)
                and np.linalg.norm(velocity) < _MAX_SPEED):
            self._warn("own", "implausible own telemetry (position %s, velocity %s): ignored",
                       position, velocity)
            return False
        self.position, self.velocity = position, velocity
        return True

    def _tick(self, now: float) -> None:
        fresh = self._own_state(now) and self.link.fix_age() < self.acfg.max_age
        if not fresh:
            if self.sysid is not None:
                self.stats.stale_own += 1
            if self._commanding:
                self._warn("stale", "no fresh own position (fix age %.2f s): no setpoint",
                           self.link.fix_age())
            return
        self._publish()
        if self.phase is AgentPhase.CONFIGURING and self._stage == "prestream" \
                and self._prestream_since is None:
            self._prestream_since = now
            self._latch_hold(self.position)
            self.log.info("streaming setpoints %.1f s before OFFBOARD",
                          self.acfg.offboard_prestream)
        if not self._commanding:
            return
        assert self.position is not None and self.velocity is not None
        age = now - (self.link.fix_time or now)
        advance = min(max(age, 0.0), self.acfg.max_extrapolation)
        position = self.position + self.velocity * advance
        own = np.concatenate([position[: self.dim], self.velocity[: self.dim]])
        if self.phase is AgentPhase.FLOCKING:
            others = self._neighbour_states(now)
            command = horizontal_command(self.law, own, others)
        else:
            if self._hold_law is None:
                self._latch_hold(position)
            others = (self._neighbour_states(now) if self.law.safety is not None
                      else np.empty((0, own.shape[0])))  # the filter alone uses them
            command = hold_command(self._hold_law, own, others)  # type: ignore[arg-type]
        accel = full_accel(self.dim, command, float(position[2]), float(self.velocity[2]),
                           self.altitude, self.acfg.alt_kp, self.acfg.alt_kd,
                           self.acfg.alt_max_accel)
        if not np.all(np.isfinite(accel)):
            self.stats.setpoints_skipped += 1
            self._warn("nan", "non-finite command %s: setpoint skipped", accel)
            return
        try:
            self.link.send_accel_ned(ENU_TO_NED @ accel)
            self.stats.setpoints_sent += 1
        except (LinkError, ValueError, OSError) as exc:
            self.stats.errors += 1
            self._warn("send", "setpoint not sent: %s", exc)

    def _neighbour_states(self, now: float) -> np.ndarray:
        assert self.table is not None
        neighbours = self.table.states(self.bus.latest(), now, self.dim)
        states = neighbours.states
        good = np.all(np.isfinite(states), axis=1) if len(neighbours) else np.zeros(0, bool)
        if not np.all(good):
            self.stats.neighbours_dropped += int(np.count_nonzero(~good))
            states = states[good]
        self.neighbours = neighbours
        self.stats.neighbour_ages.extend(neighbours.ages[good].tolist())
        return states

    def _flags(self) -> StatusFlags:
        link = self.link
        flags = StatusFlags(0)
        if link.armed:
            flags |= StatusFlags.ARMED
        if link.airborne or (self.phase in COMMANDING and self.phase is not AgentPhase.TAKING_OFF):
            flags |= StatusFlags.AIRBORNE
        if self._commanding and self._in_control:
            flags |= StatusFlags.IN_CONTROL
        if self.phase is AgentPhase.FLOCKING:
            flags |= StatusFlags.FLOCKING
        if self.phase is AgentPhase.PILOT:
            flags |= StatusFlags.PILOT_OVERRIDE
        if self.phase is AgentPhase.LANDING:
            flags |= StatusFlags.LANDING
        return flags

    def _publish(self) -> None:
        if self.member is None or self.sysid is None:
            return
        assert self.position is not None and self.velocity is not None
        flavour = {link_modes.ARDUPILOT: Flavour.ARDUPILOT,
                   link_modes.PX4: Flavour.PX4}.get(self.link.flavour, Flavour.UNKNOWN)
        mode = "".join(ch for ch in self.link.mode if 32 <= ord(ch) < 127)[:MODE_LENGTH]
        record = StateRecord(
            sysid=self.sysid, seq=self._seq, time=float(self.link.fix_time or time.time()),
            position=tuple(float(v) for v in self.position),  # type: ignore[arg-type]
            velocity=tuple(float(v) for v in self.velocity),  # type: ignore[arg-type]
            flags=self._flags(), flavour=flavour, mode=mode)
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        self._check_impostor()
        try:
            self.member.publish(record)
            self.stats.published += 1
            self._published.append((record.seq, record.time))
        except (ValueError, RuntimeError) as exc:
            self.stats.errors += 1
            self._warn("publish", "state not published: %s", exc)

    def _check_impostor(self) -> None:
        """Warn when a state on our own key was not ours: two agents share a sysid."""
        got = self.bus.state(self.sysid) if self.sysid is not None else None
        if got is None or (got.record.seq, got.record.time) in self._published:
            return
        self.stats.impostor_states += 1
        self._warn("impostor", "another agent publishes as sysid %d (at %s): give every "
                   "vehicle its own SYSID_THISMAV / MAV_SYS_ID", self.sysid,
                   np.round(got.record.position, 1))

    # ---------------------------------------------------------------- exit
    def _begin_exit(self, why: str) -> None:
        """Stop commanding and ask for the exit mode (non-blocking)."""
        self._commanding = False
        link = self.link
        if not link.armed or link.sysid is None:
            return
        if self.phase in (AgentPhase.PILOT, AgentPhase.LANDING, AgentPhase.DONE):
            return
        if link.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            self.log.info("%s: on the ground, disarming", why)
            self._exit_mode = "disarmed"
            self._exit = [link.arm(False)]
            return
        if self.acfg.exit_action == "land":
            names = ["LAND"]
        elif link.flavour == link_modes.ARDUPILOT:
            names = ["BRAKE", "LOITER"]
        else:
            names = ["HOLD"]
        self.log.info("%s: leaving the vehicle in %s", why, names[0])
        self._exit_mode = names[0]
        self._exit_fallbacks = names[1:]
        self._exit = [link.set_mode(names[0])]

    def _exit_pending(self) -> bool:
        """Advance the exit request; True while waiting for an ack."""
        if self._shut or not self._exit:
            return False
        pending = self._exit[-1]
        if not pending.done:
            return True
        if pending.error is not None and self._exit_fallbacks:
            name = self._exit_fallbacks.pop(0)
            self.log.warning("%s; trying %s", pending.error, name)
            self._exit_mode = name
            self._exit.append(self.link.set_mode(name))
            return True
        return False

    def _finish_exit(self) -> None:
        if self._shut:
            return
        self._shut = True
        if self._exit:
            pending = self._exit[-1]
            if pending.ok:
                self.log.info("vehicle left in %s", self._exit_mode)
            else:
                self.log.error("could not leave the vehicle in %s (%s): it keeps its mode; "
                               "with no setpoints ArduPilot stops after GUID_TIMEOUT, PX4 "
                               "fails over after COM_OF_LOSS_T", self._exit_mode,
                               pending.error or "no ack before the shutdown timeout")
        for closer in (self.member.close if self.member else None, self.link.close):
            if closer is None:
                continue
            try:
                closer()
            except Exception as exc:  # never raise from shutdown
                self.log.warning("closing: %s", exc)
        self.log.info("shut down in phase %s: %s", self.phase.value, self.stats.summary())

    def shutdown(self) -> None:
        """Safe exit: stop commanding, leave the vehicle in hold (ArduPilot BRAKE, else
        LOITER; PX4 HOLD) or LAND (``agent.exit_action``), close the member and the link.

        Blocks only to wait for the mode ack (at most ``command_timeout`` x (retries + 1)).
        Never raises.
        """
        shutdown_agents([self])


def shutdown_agents(agents: Sequence[Agent], timeout: float | None = None) -> None:
    """Shut down several agents at once (their exit-mode commands in parallel). Never raises."""
    live = [a for a in agents if not a._shut]
    for agent in live:
        try:
            if not agent._exit:
                agent._begin_exit("shutting down")
            agent.link.poll()
        except Exception:
            agent.log.exception("beginning shutdown")
    if timeout is None:
        timeout = max((a.acfg.command_timeout * (a.acfg.command_retries + 1) for a in live),
                      default=0.0) + 0.5
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        waiting = False
        for agent in live:
            try:
                agent.link.poll()
                waiting |= agent._exit_pending()
            except Exception:
                agent.log.exception("during shutdown")
        if not waiting:
            break
        time.sleep(0.01)
    for agent in live:
        try:
            agent._finish_exit()
        except Exception:
            agent.log.exception("finishing shutdown")


def run_agents(agents: Sequence[Agent], stop: threading.Event) -> None:
    """Step ``agents`` at their control rate until ``stop`` is set or all are finished.

    Sleeps to the next agent's deadline (never longer than one period); a tick later than
    half a period is counted late by the agent. Does not shut the agents down: call
    :func:`shutdown_agents` (or :meth:`Agent.shutdown`) afterwards.
    """
    if not agents:
        return
    period = min(a.period for a in agents)
    while not stop.is_set():
        for agent in agents:
            agent.step()
        if all(a.finished for a in agents):
            return
        delay = min(a.next_deadline for a in agents) - time.time()
        if delay > 0.0:
            stop.wait(min(delay, period))
