"""The flock agent: one vehicle's lifecycle and control loop (DESIGN sections 2, 3, 5).

An :class:`Agent` is given an :class:`~swarm_bridge.link.interface.AutopilotLink` to its
autopilot (:meth:`Agent.connect` opens a :class:`~swarm_bridge.link.MavlinkLink`) and the
process's :class:`~swarm_bridge.share.bus.SwarmBus`. :meth:`Agent.step` never blocks: it
drains MAVLink, watches for a pilot taking over, reads swarm commands, advances the
lifecycle and runs a control tick when one is due. The parts:

- :mod:`.phases`: the phases and the transitions allowed between them;
- :mod:`.take_control`: the autopilot's take-control sequence, chosen once from the flavour;
- :mod:`.schedule` (when ticks are due), :mod:`.tick` (own state, neighbours, command,
  setpoint), :mod:`.publish` (the state on the bus), :mod:`.impostor` (duplicate sysid);
- :mod:`.pilot` (someone else flies the vehicle), :mod:`.exit` (leaving it safe, landing);
- :mod:`.host`: the loop that steps one or many agents, and their shutdown.

``start`` is the swarm command, or ``agent.start = immediately``; an agent that becomes
READY after the command was sent (a late joiner) starts when a fresh neighbour's state
says it is flocking. Times: UNIX epoch seconds.

A vehicle that reboots (its boot clock, ``time_boot_ms`` of GLOBAL_POSITION_INT or
SYSTEM_TIME, starts again: :mod:`swarm_bridge.link.boot_clock`) comes back disarmed, on
the ground or falling, in its boot mode, with its streams reset. The heartbeat shows that
first, so the agent stops commanding as for a pilot take-over (PILOT) and asks for
SYSTEM_TIME again to tell the two apart. Once the reboot is seen, whatever the phase:

- ``agent.on_reboot = "leave"`` (the default, what a ground station does: a vehicle that
  restarted in flight needs a person to look at it): the error is logged with the boot
  clock's jump, no setpoint or command is sent to the vehicle again, the agent leaves the
  swarm at once (its liveliness token goes, so every neighbour drops it) and ends in
  phase REBOOTED; ``swarm-bridge agent`` exits with status 1 and says so.
- ``agent.on_reboot = "retake"``: the error is logged and the agent takes control again
  from the start (streams, mode, arm, take-off), then rejoins the flock as a late joiner;
  not while landing (it is done), nor when a pilot had the vehicle before the reboot
  (PILOT for longer than :data:`PILOT_REBOOT_WINDOW`): then as ``leave``.
"""

from __future__ import annotations

import functools
import logging
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import mavsign
from swarm_bridge.agent.batch import LawBatch
from swarm_bridge.agent.exit import ExitProcedure, Landing
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.impostor import ImpostorWatch
from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.phases import (
    AIRBORNE_CONTROL,
    COMMANDING,
    TAKING_CONTROL,
    TERMINAL,
    AgentPhase,
    Lifecycle,
)
from swarm_bridge.agent.pilot import PilotWatch
from swarm_bridge.agent.publish import StatePublisher, status_flags
from swarm_bridge.agent.schedule import TickClock
from swarm_bridge.agent.stats import AgentStats
from swarm_bridge.agent.take_control import TakeControl, TakeControlError, take_control_for
from swarm_bridge.agent.tick import (
    BrakeCause,
    ControlTick,
    Decision,
    Neighbourhood,
    enu_state,
    plausible,
)
from swarm_bridge.config import Config
from swarm_bridge.flock.law import FlockLaw
from swarm_bridge.frames import SwarmFrame
from swarm_bridge.link import LinkError, MavlinkLink
from swarm_bridge.link.interface import AutopilotLink
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import StateRecord, StatusFlags
from swarm_bridge.share.neighbours import Neighbours, NeighbourTable

log = logging.getLogger("swarm_bridge.agent")

PILOT_WATCHED = COMMANDING | {AgentPhase.CONFIGURING}
"""Phases in which a vehicle in GUIDED / OFFBOARD under the agent is watched for a pilot."""
PILOT_REBOOT_WINDOW = 5.0
"""s: a reboot seen this soon after the agent went to PILOT is what sent it there (the
heartbeat shows a reboot before the boot clock does); later, a pilot had the vehicle."""


class Agent:
    """One flock agent flying one vehicle; see the module docstring.

    Parameters
    ----------
    config:
        The validated configuration (``[agent]``, ``[flock]``, ``[swarm]``).
    link:
        The session with the autopilot (any :class:`AutopilotLink`); the agent closes it
        when it shuts down.
    bus:
        The process's :class:`SwarmBus` (shared by every hosted agent).
    tick_phase:
        The ticks' phase in the period (s): deadlines at the UNIX times ``k period +
        tick_phase`` (a host's tick groups, :func:`~swarm_bridge.agent.schedule.group_phase`);
        None: the first tick at the first step.
    law:
        The flock law, default :meth:`build_law` of ``config``; agents hosted together
        share one so that their commands are computed in one batch
        (:mod:`swarm_bridge.agent.batch`).
    """

    def __init__(self, config: Config, link: AutopilotLink, bus: SwarmBus, *,
                 tick_phase: float | None = None, law: FlockLaw | None = None) -> None:
        self.config = config
        self.acfg = config.agent
        self.link = link
        self.bus = bus
        self.stats = AgentStats()
        self.sysid: int | None = None
        """The vehicle's sysid once its heartbeat was heard: the agent's swarm identity."""
        self.failure: str | None = None
        self.log = AgentLog(log, lambda: self.name)
        self.lifecycle = Lifecycle(self.log)
        self.frame = SwarmFrame.from_origin(config.swarm.origin)
        self.dim = config.swarm.dim
        self.altitude = (config.agent.altitude if self.dim == 3 and config.agent.altitude
                         else config.swarm.altitude)
        """The take-off altitude (m, ENU up): ``agent.altitude`` in a 3-D flock, else
        ``swarm.altitude``."""
        self.period = 1.0 / self.acfg.rate
        self.clock = TickClock(self.period, self.stats, tick_phase)
        self.controller = ControlTick(link, law or self.build_law(config), self.acfg,
                                      self.dim, config.swarm.altitude, self.stats, self.log,
                                      neighbours_expected=config.swarm.n > 1,
                                      takeoff_altitude=self.altitude)
        self.exit = ExitProcedure(link, self.acfg.exit_action, self.log)
        self.pilot = PilotWatch()
        self.impostors = ImpostorWatch()
        self.control: TakeControl | None = None
        self.neighbourhood: Neighbourhood | None = None
        self.publisher: StatePublisher | None = None
        self.landing: Landing | None = None
        self.position: np.ndarray | None = None
        """ENU (3,) m of the last plausible own fix."""
        self.velocity: np.ndarray | None = None
        """ENU (3,) m/s of the last plausible own fix."""
        self._cursor = bus.command_cursor()
        self._start_requested = self.acfg.start == "immediately"
        self._join_check = 0.0  # s (UNIX): when a READY agent next looks for a flying flock
        self._started = time.time()
        self._shut = False
        self._reboots = link.reboots  # reboots of the vehicle already handled
        self._pilot_since = 0.0  # s (UNIX): when the agent went to PILOT

    @staticmethod
    def build_law(config: Config) -> FlockLaw:
        """The flock law of ``config`` (``[flock]``, ``[safety]``, the strategies' sections,
        the obstacles, a 3-D flock's altitude bounds) for its ``swarm.dim``."""
        return FlockLaw.from_sections(config.flock, config.swarm.dim, safety=config.safety,
                                      olfati_saber=config.olfati_saber, spaced=config.spaced,
                                      obstacles=config.obstacles,
                                      altitudes=config.altitude_bounds)

    @classmethod
    def connect(cls, config: Config, connection: str, bus: SwarmBus, *,
                sysid: int | None = None, tick_phase: float | None = None,
                law: FlockLaw | None = None) -> Agent:
        """An agent on a new :class:`MavlinkLink` to ``connection`` (a pymavlink string).

        ``sysid`` is the vehicle to fly; default ``agent.sysid``, and 0 there takes the
        first autopilot heard.

        Raises
        ------
        swarm_bridge.link.ConnectError
            If the connection string cannot be opened.
        """
        acfg = config.agent
        want = sysid if sysid else (acfg.sysid or None)
        key_file = config.mavlink.signing_key
        signing = {} if not key_file else {
            "signing_key": mavsign.read_key(key_file),
            "signing_timestamps": mavsign.TimestampStore(f"{key_file}.timestamp")}
        link = MavlinkLink(connection, sysid=want, command_timeout=acfg.command_timeout,
                           command_retries=acfg.command_retries,
                           heartbeat_timeout=acfg.heartbeat_timeout, **signing)
        return cls(config, link, bus, tick_phase=tick_phase, law=law)

    # ---------------------------------------------------------------- properties
    @property
    def name(self) -> str:
        return f"agent {self.sysid}" if self.sysid else f"agent {self.link.connection}"

    @property
    def phase(self) -> AgentPhase:
        return self.lifecycle.phase

    @property
    def law(self) -> FlockLaw:
        """The flock law (its destination moved by ``goto``)."""
        return self.controller.law

    @property
    def neighbours(self) -> Neighbours | None:
        """The neighbours of the last decision."""
        return None if self.neighbourhood is None else self.neighbourhood.last

    @property
    def next_deadline(self) -> float:
        """UNIX time (s) of the next control tick."""
        return self.clock.next_deadline(time.time())

    @property
    def finished(self) -> bool:
        return self.phase in TERMINAL

    @property
    def commanding(self) -> bool:
        """The agent sends setpoints at its ticks (flying, or PX4 taking control)."""
        if self.exit.begun:
            return False
        if self.phase in AIRBORNE_CONTROL:
            return True
        return (self.phase in TAKING_CONTROL and self.control is not None
                and self.control.streaming)

    @property
    def in_control(self) -> bool:
        """The vehicle reached GUIDED / OFFBOARD under this agent."""
        return self.control is not None and self.control.in_control

    def status(self) -> str:
        """A one-line status: phase, mode, position, neighbours, ticks; while taking control,
        the step and the autopilot's latest reason for not arming."""
        pos = ("-" if self.position is None else
               "({:.1f}, {:.1f}, {:.1f})".format(*self.position))
        neighbours = self.neighbours
        s = self.stats
        line = (f"{self.name} {self.phase.value} mode={self.link.mode or '-'} "
                f"armed={int(self.link.armed)} pos={pos} "
                f"neighbours={0 if neighbours is None else len(neighbours)} ticks={s.ticks} "
                f"late={s.late_ticks} setpoints={s.setpoints_sent} skipped={s.setpoints_skipped}")
        control = self.control
        cause = self.controller.brake_cause
        if cause is not None and self.commanding:
            line += f" braking={cause.value}"
        if self.phase in TAKING_CONTROL and control is not None:
            line += f" step={control.step.name.lower()}"
            if control.reason is not None:
                line += f' reason="{control.reason}"'
        return line

    # ---------------------------------------------------------------- the step
    def step(self, now: float | None = None, batch: LawBatch | None = None) -> None:
        """Drain MAVLink, advance the lifecycle, run a control tick when due. Never blocks.

        ``now`` is UNIX time in seconds (default ``time.time()``). With a ``batch``, a
        flock command is left in it, and sent when the host runs the batch. Never raises:
        an unexpected error is logged and counted, and the agent goes on.
        """
        if self._shut:
            return
        now = time.time() if now is None else now
        try:
            self.link.poll()
            self._check_reboot(now)
            self._check_pilot(now)
            self._read_commands()
            self._advance(now)
            if self.clock.due(now):
                self._tick(now, batch)
        except Exception:  # the loop must survive a bug; it is logged with its traceback
            self.stats.errors += 1
            self.log.exception("unexpected error in step (phase %s)", self.phase.value)

    def _set_phase(self, phase: AgentPhase, why: str) -> None:
        """Move to ``phase``; READY and HOLDING latch the hold point where the vehicle is
        (READY in a 3-D flock: at its take-off altitude, so that a climb's overshoot
        returns to the vehicle's own layer)."""
        if self.lifecycle.move(phase, why) and phase in (AgentPhase.READY, AgentPhase.HOLDING) \
                and self.position is not None:
            self.controller.hold_at(self.position, climb=phase is AgentPhase.READY)

    def _fail(self, why: str) -> None:
        self.failure = why
        self.log.error("failed to take control: %s", why)
        self._set_phase(AgentPhase.FAILED, why)
        if self.link.armed:
            self.exit.begin("the agent failed", self.phase)

    def _check_pilot(self, now: float) -> None:
        """Once in GUIDED/OFFBOARD, any other mode (or a disarm) means someone else flies."""
        if not self.in_control or self.phase not in PILOT_WATCHED:
            return
        why = self.pilot.taken(self.link)
        if why is not None:
            self.log.warning("stopping all commands: %s", why)
            self._set_phase(AgentPhase.PILOT, why)
            self._pilot_since = now
            # a rebooted autopilot looks the same and streams nothing yet: its boot clock
            # tells (see the module docstring)
            self.link.request_interval(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0)

    def _check_reboot(self, now: float) -> None:
        """Follow ``agent.on_reboot`` once the link sees the vehicle's boot clock restart."""
        reboots = self.link.reboots
        if reboots == self._reboots:
            return
        self._reboots = reboots
        phase = self.phase
        if self.sysid is None or self.finished or phase is AgentPhase.CONNECTING:
            return
        why = (f"vehicle {self.sysid} rebooted in phase {phase.value} (its boot clock "
               f"restarted): it is disarmed and its streams are reset")
        retake = self.acfg.on_reboot == "retake"
        if retake and phase is AgentPhase.LANDING:
            self.log.error("%s; it was landing: done", why)
            self._set_phase(AgentPhase.DONE, "the vehicle rebooted while landing")
            return
        if retake and phase is AgentPhase.PILOT and now - self._pilot_since > PILOT_REBOOT_WINDOW:
            retake = False  # a pilot had the vehicle before it rebooted: not ours to take
            why += f" (a pilot had it for {now - self._pilot_since:.0f} s: not taken again)"
        if retake:
            self.log.error("%s; taking control again (agent.on_reboot = retake)", why)
            self.control = take_control_for(self.link, self.acfg, self.altitude, self.log)
            self.pilot = PilotWatch()
            self.controller.hold_law = None
            self._set_phase(AgentPhase.CONFIGURING, "the vehicle rebooted: agent.on_reboot = "
                                                    "retake")
            return
        self.failure = (f"{why}; no setpoint or command goes to it again and the agent left "
                        f"the swarm (agent.on_reboot = leave): check the vehicle, then restart "
                        f"the agent, or set agent.on_reboot = \"retake\" to take off again")
        self.log.error("%s", self.failure)
        self._set_phase(AgentPhase.REBOOTED, "the vehicle rebooted: agent.on_reboot = leave")
        if self.publisher is not None:
            self.publisher.close()
            self.publisher = None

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
            self.controller.goto(target)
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
                self._set_phase(AgentPhase.LANDING, "swarm command land")
                self.landing = Landing(self.link, self.log)
            else:
                self._set_phase(AgentPhase.DONE, "swarm command land on the ground")

    # ---------------------------------------------------------------- lifecycle
    def _advance(self, now: float) -> None:
        phase = self.phase
        if phase is AgentPhase.CONNECTING:
            self._connecting(now)
        elif phase in TAKING_CONTROL:
            self._taking_control(now)
        elif phase is AgentPhase.READY:
            self._ready(now)
        elif phase is AgentPhase.LANDING and self.landing is not None and self.landing.landed():
            self._set_phase(AgentPhase.DONE, "landed and disarmed")
        if not self.link.connected and self.commanding:  # (the cheaper test first)
            self.log.every("link", 5.0, "no autopilot heartbeat for %.1f s on %s",
                           self.acfg.heartbeat_timeout, self.link.connection)

    def _connecting(self, now: float) -> None:
        link = self.link
        if link.sysid is None:
            if now - self._started > self.acfg.connect_timeout:
                self._fail(f"no autopilot heartbeat on {link.connection} within "
                           f"{self.acfg.connect_timeout:g} s")
            return
        self.sysid = int(link.sysid)
        self.controller.use_form_for(link.flavour, self.frame)
        try:
            self.control = take_control_for(link, self.acfg, self.altitude, self.log)
        except TakeControlError as exc:
            self._fail(str(exc))
            return
        self.log.info("connected: %s, mode %s, %s", link.flavour, link.mode,
                      "armed" if link.armed else "disarmed")
        table = NeighbourTable(self.sysid, min(self.acfg.max_age, self.acfg.neighbour_timeout),
                               self.acfg.max_extrapolation)
        self.neighbourhood = Neighbourhood(table, self.bus, self.dim, self.stats)
        try:
            member = self.bus.member(self.sysid)
        except (ValueError, RuntimeError) as exc:
            self._fail(f"cannot join swarm {self.bus.swarm} as {self.sysid}: {exc}")
            return
        self.publisher = StatePublisher(member, self.sysid, self.stats, self.log)
        self._set_phase(AgentPhase.CONFIGURING, "autopilot heartbeat received")

    def _taking_control(self, now: float) -> None:
        control = self.control
        assert control is not None
        try:
            control.advance(now, self.position, self.velocity)
        except (LinkError, TakeControlError) as exc:
            self._fail(str(exc))
            return
        if control.climbing:
            self._set_phase(AgentPhase.TAKING_OFF, f"climbing to {self.altitude:g} m")
        elif control.done:
            self._set_phase(AgentPhase.READY, "in control in the air" if control.airborne_start
                            else f"airborne at {self.position[2]:.1f} m")

    def _ready(self, now: float) -> None:
        if self._start_requested:
            self._start_requested = False
            self._set_phase(AgentPhase.FLOCKING, "start (" + (
                "agent.start = immediately" if self.acfg.start == "immediately"
                else "swarm command received earlier") + ")")
        elif now >= self._join_check and (flocking := self._flocking_neighbours(now)):
            self._set_phase(AgentPhase.FLOCKING,
                            f"joining a flock already flying (sysids {flocking} flocking)")

    def _flocking_neighbours(self, now: float) -> list[int]:
        """Sysids of fresh neighbours that say they are flocking: a late joiner that missed
        the ``start`` command joins them (the command is not repeated for it). Looked at
        once per control period, not at every step."""
        self._join_check = now + self.period
        return sorted(sysid for sysid, got in self.bus.latest().items()
                      if sysid != self.sysid and StatusFlags.FLOCKING in got.record.flags
                      and now - got.record.time < self.acfg.max_age)

    # ---------------------------------------------------------------- control tick
    def _own_state(self) -> bool:
        """Read the own fix into ``position`` / ``velocity``; True if it is fresh (received
        less than ``agent.max_age`` ago)."""
        link = self.link
        if link.fix is None or link.fix_time is None:
            return False
        if self.phase in TAKING_CONTROL and self._too_far(link.fix.lat, link.fix.lon):
            return False
        position, velocity = enu_state(link.fix, self.frame)
        if not plausible(position, velocity):
            self.log.every("own", 5.0, "implausible own telemetry (position %s, velocity %s): "
                           "ignored", position, velocity)
            return False
        self.position, self.velocity = position, velocity
        return link.fix_age() < self.acfg.max_age

    def _too_far(self, lat: float, lon: float) -> bool:
        """Fail the agent if the vehicle at (lat, lon) deg is farther than
        ``agent.max_origin_distance`` from ``swarm.origin``: the config's origin is not the
        vehicle's site, and no flock command would make sense."""
        distance = self.frame.ground_distance(lat, lon)
        limit = self.acfg.max_origin_distance
        if distance <= limit:
            return False
        f = self.frame
        self._fail(f"the vehicle at ({lat:.6f}, {lon:.6f}) is {distance / 1000.0:,.1f} km from "
                   f"swarm.origin ({f.lat0:.6f}, {f.lon0:.6f}, {f.alt0:g}), farther than "
                   f"agent.max_origin_distance = {limit / 1000.0:g} km: set swarm.origin to "
                   f"the flying site")
        return True

    def _tick(self, now: float, batch: LawBatch | None) -> None:
        """One control tick at UNIX time ``now``: publish the own state (left in ``batch``
        if there is one), then send the command (left in ``batch`` if the flock law
        computes it), or, taking off or in the
        air, brake through the autopilot (:meth:`ControlTick.stop`) when the own fix is
        stale or the tick is more than ``agent.max_lateness`` periods late."""
        fresh = self._own_state()
        if fresh:
            self._publish(batch)
        elif self.sysid is not None:
            self.stats.stale_own += 1
        if not self.commanding or (not fresh and self.phase not in COMMANDING):
            return  # a stale fix before the take-off (PX4 streaming first) sends nothing
        if not fresh:
            self.controller.stop(BrakeCause.OWN_FIX, f"no own fix newer than "
                                 f"{self.link.fix_age():.2f} s (agent.max_age = "
                                 f"{self.acfg.max_age:g} s)")
            return
        if self._brake_if_late(self.clock.lateness, "control tick"):
            return
        if self.phase in AIRBORNE_CONTROL and self._brake_for_old_neighbour(now, batch):
            return
        neighbourhood, fix_time = self.neighbourhood, self.link.fix_time
        assert neighbourhood is not None and fix_time is not None
        decision = self.controller.decide(now, self.position, self.velocity, fix_time,
                                          neighbourhood,
                                          flocking=self.phase is AgentPhase.FLOCKING,
                                          climbing=self.phase in TAKING_CONTROL, batch=batch)
        if batch is None or not decision.pending:
            self.controller.send(decision, self.controller.command_of(decision))
        elif decision.selecting:
            batch.add_selecting(self._send, decision, neighbourhood.table, self.bus,
                                self.dim, functools.partial(self._among, now - fix_time))
        else:
            batch.add(self._send, decision)

    def _brake_if_late(self, late: float, what: str) -> bool:
        """Brake through the autopilot (:attr:`BrakeCause.LATE_TICK`) if ``what`` comes
        ``late`` s after its time, more than ``agent.max_lateness`` periods; True if so."""
        if late <= self.acfg.max_lateness * self.period:
            return False
        self.controller.stop(BrakeCause.LATE_TICK, f"{what} {late:.2f} s late "
                             f"(agent.max_lateness = {self.acfg.max_lateness:g} periods of "
                             f"{self.period:g} s)")
        return True

    def _brake_for_old_neighbour(self, now: float, batch: LawBatch | None) -> bool:
        """Brake through the autopilot (:attr:`BrakeCause.OLD_NEIGHBOUR`) if a live
        neighbour within ``agent.old_neighbour_range`` was last heard longer ago than
        ``agent.old_neighbour_age`` while another was heard since (in the table of the
        ``batch``, if there is one); True if so."""
        reach, limit = self.acfg.old_neighbour_range, self.acfg.old_neighbour_age
        assert self.neighbourhood is not None
        old = (self.neighbourhood.old_near(now, self.position, reach, limit, batch)
               if reach > 0.0 else None)
        if old is None:
            return False
        sysid, age, distance = old
        self.controller.stop(BrakeCause.OLD_NEIGHBOUR,
                             f"neighbour {sysid} {distance:.1f} m away last heard {age:.2f} s "
                             f"ago (agent.old_neighbour_range = {reach:g} m, "
                             f"agent.old_neighbour_age = {limit:g} s)")
        return True

    def _among(self, own_age: float, decision: Decision,
               neighbours: Neighbours | None) -> Decision | None:
        """The flock-law ``decision`` among the ``neighbours`` a batch selected (None: the
        batched selection failed: selected here from the bus's table),
        the own fix ``own_age`` s old (:meth:`ControlTick.among`); None after an error,
        which is logged and counted; never raises."""
        neighbourhood = self.neighbourhood
        assert neighbourhood is not None
        try:
            if neighbours is None:
                neighbours = neighbourhood.select(decision.now)
            return self.controller.among(decision, neighbourhood, neighbours, own_age,
                                         batch=True)
        except Exception:  # the loop must survive a bug; it is logged with its traceback
            self.stats.errors += 1
            self.log.exception("unexpected error completing the flock command")
            return None

    def _send(self, decision: Decision, command: np.ndarray | None) -> None:
        """Send a command computed in a batch (None: compute this agent's own), or brake if
        the batch ran more than ``agent.max_lateness`` periods after the decision (the
        host starved while it stepped the agents due with this one); never raises."""
        try:
            if self._brake_if_late(time.time() - decision.now, "batched flock command"):
                return
            if command is None:
                command = self.controller.command_of(decision)
            self.controller.send(decision, command)
        except Exception:  # the loop must survive a bug; it is logged with its traceback
            self.stats.errors += 1
            self.log.exception("unexpected error sending the flock command")

    def _publish(self, batch: LawBatch | None) -> None:
        """Publish the own state (when ``batch`` runs, if there is one), after checking
        that nobody else publishes under the agent's sysid."""
        publisher = self.publisher
        if publisher is None or self.sysid is None:
            return
        link = self.link
        flags = status_flags(self.phase, link.armed, link.airborne, self.commanding,
                             self.in_control)
        record = publisher.record(link.fix_time or time.time(), self.position, self.velocity,
                                  flags, link.flavour, link.mode)
        got = self.bus.state(self.sysid, fresh=False)  # drained by the last tick's read
        if self.impostors.foreign(got):
            self.stats.impostor_states += 1
            self.log.every("impostor", 5.0, "another agent publishes as sysid %d (at %s): give "
                           "every vehicle its own SYSID_THISMAV / MAV_SYS_ID", self.sysid,
                           tuple(round(v, 1) for v in got.record.position))
        # the agreed-centroid record as it is now, before this tick's consensus step
        centroid = self.controller.centroid_record()
        if batch is None:
            self._put(publisher, record, centroid)
        else:
            batch.publish(functools.partial(self._put, publisher, record, centroid))

    def _put(self, publisher: StatePublisher, record: StateRecord,
             centroid: tuple[tuple[float, float, float], float] | None) -> None:
        """Put ``record`` on the bus with the agreed-centroid record ``centroid`` (offset ENU
        m, degree; None: none) and note it as the agent's own; never raises."""
        try:
            if publisher.publish(record, centroid):
                self.impostors.published(record)
        except Exception:  # the loop must survive a bug; it is logged with its traceback
            self.stats.errors += 1
            self.log.exception("unexpected error publishing the state")

    # ---------------------------------------------------------------- shutdown
    @property
    def shut(self) -> bool:
        """The agent has shut down (its link and membership closed)."""
        return self._shut

    @property
    def shutdown_timeout(self) -> float:
        """Seconds an exit request may take: ``command_timeout`` x (retries + 1)."""
        return self.acfg.command_timeout * (self.acfg.command_retries + 1)

    def begin_shutdown(self, why: str = "shutting down") -> None:
        """Stop commanding and ask for the exit mode (non-blocking; see :mod:`.exit`)."""
        if not self._shut:
            self.exit.begin(why, self.phase)

    def shutdown_step(self) -> bool:
        """Poll the link and advance the exit request; True while its ack is awaited."""
        if self._shut:
            return False
        self.link.poll()
        return self.exit.waiting()

    def finish_shutdown(self) -> None:
        """Say how the vehicle was left, leave the swarm, close the link. Idempotent."""
        if self._shut:
            return
        self._shut = True
        self.exit.report()
        closers = [self.link.close] if self.publisher is None else [self.publisher.close,
                                                                    self.link.close]
        for closer in closers:
            try:
                closer()
            except Exception as exc:  # never raise from shutdown
                self.log.warning("closing: %s", exc)
        self.log.info("shut down in phase %s: %s", self.phase.value, self.stats.summary())

    def shutdown(self) -> None:
        """Safe exit: stop commanding, leave the vehicle in hold (ArduPilot BRAKE, else
        LOITER; PX4 HOLD) or LAND (``agent.exit_action``), close the member and the link.

        Blocks only to wait for the mode ack (at most :attr:`shutdown_timeout` + 0.5 s).
        Never raises.
        """
        shutdown_agents([self])
