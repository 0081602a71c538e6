"""The agent's lifecycle as data: its phases and the transitions allowed between them.

::

    CONNECTING -> CONFIGURING -> TAKING_OFF -> READY --start--> FLOCKING <--> HOLDING
                        \\-------(already airborne)--/  \\------- land ------> LANDING -> DONE
    any commanding phase -- vehicle leaves GUIDED/OFFBOARD or is disarmed --> PILOT
    a refused or timed-out step of taking control --> FAILED
    the vehicle reboots (any phase in control, PILOT too) --> REBOOTED (agent.on_reboot =
        leave), or back to CONFIGURING (agent.on_reboot = retake; DONE while LANDING)

:data:`TRANSITIONS` is the whole table; :class:`Lifecycle` holds the current phase and
raises :class:`PhaseError` on a move the table does not allow.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Mapping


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
    REBOOTED = "rebooted"

    # members are singletons compared by identity: the identity hash, not Enum's hash of
    # the name (a Python call, 0.8 % of a SITL worker's agent steps at N = 200)
    __hash__ = object.__hash__


P = AgentPhase
_REBOOT = frozenset({P.REBOOTED, P.CONFIGURING})
TRANSITIONS: Mapping[AgentPhase, frozenset[AgentPhase]] = {
    P.CONNECTING: frozenset({P.CONFIGURING, P.LANDING, P.DONE, P.FAILED}),
    P.CONFIGURING: frozenset({P.TAKING_OFF, P.READY, P.LANDING, P.PILOT, P.DONE, P.FAILED,
                              P.REBOOTED}),
    P.TAKING_OFF: frozenset({P.READY, P.LANDING, P.PILOT, P.DONE, P.FAILED}) | _REBOOT,
    P.READY: frozenset({P.FLOCKING, P.HOLDING, P.LANDING, P.PILOT, P.DONE}) | _REBOOT,
    P.FLOCKING: frozenset({P.HOLDING, P.LANDING, P.PILOT, P.DONE}) | _REBOOT,
    P.HOLDING: frozenset({P.FLOCKING, P.LANDING, P.PILOT, P.DONE}) | _REBOOT,
    P.LANDING: frozenset({P.DONE, P.REBOOTED}),
    P.PILOT: _REBOOT,
    P.DONE: frozenset(),
    P.FAILED: frozenset(),
    P.REBOOTED: frozenset(),
}
"""Phase -> the phases it may move to. LANDING and DONE are reached from a swarm ``land``
(DONE when the vehicle is on the ground), PILOT when someone else takes the vehicle; a
reboot of the vehicle is the only way out of PILOT (a rebooted vehicle shows the
take-over's signs first: another mode, disarmed)."""

TAKING_CONTROL = frozenset({P.CONFIGURING, P.TAKING_OFF})
"""Phases in which a take-control sequence runs (the climb included)."""
AIRBORNE_CONTROL = frozenset({P.READY, P.FLOCKING, P.HOLDING})
"""Phases in which the agent flies the vehicle at the flight altitude."""
COMMANDING = frozenset({P.TAKING_OFF}) | AIRBORNE_CONTROL
TERMINAL = frozenset({P.DONE, P.FAILED, P.REBOOTED})
"""The agent has nothing left to do (PILOT has no way out but a reboot, and still
publishes)."""


class PhaseError(RuntimeError):
    """A phase change that :data:`TRANSITIONS` does not allow (a bug in the agent)."""


class Lifecycle:
    """The current phase; moves only along :data:`TRANSITIONS`, each move logged with why."""

    def __init__(self, log: logging.Logger | logging.LoggerAdapter,
                 phase: AgentPhase = AgentPhase.CONNECTING) -> None:
        self.phase = phase
        self._log = log

    def move(self, phase: AgentPhase, why: str) -> bool:
        """Go to ``phase`` (False, nothing done, if already there).

        Raises
        ------
        PhaseError
            If the table has no transition from the current phase to ``phase``.
        """
        if phase is self.phase:
            return False
        if phase not in TRANSITIONS[self.phase]:
            raise PhaseError(f"no transition {self.phase.value} -> {phase.value} ({why})")
        self._log.info("%s -> %s: %s", self.phase.value, phase.value, why)
        self.phase = phase
        return True
