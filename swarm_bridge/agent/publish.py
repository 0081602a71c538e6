"""The agent's state on the bus: status flags and one :class:`StateRecord` per tick."""

from __future__ import annotations

import numpy as np

from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.phases import COMMANDING, AgentPhase
from swarm_bridge.agent.stats import AgentStats
from swarm_bridge.link import modes as link_modes
from swarm_bridge.share.bus import Member
from swarm_bridge.share.codec import (
    MODE_LENGTH,
    CentroidRecord,
    Flavour,
    StateRecord,
    StatusFlags,
)

FLAVOURS = {link_modes.ARDUPILOT: Flavour.ARDUPILOT, link_modes.PX4: Flavour.PX4}
"""Link flavour name -> the flavour on the wire (else UNKNOWN)."""
_PHASE_FLAGS = {AgentPhase.FLOCKING: int(StatusFlags.FLOCKING),
                AgentPhase.PILOT: int(StatusFlags.PILOT_OVERRIDE),
                AgentPhase.LANDING: int(StatusFlags.LANDING)}
_ARMED, _AIRBORNE, _IN_CONTROL = (int(StatusFlags.ARMED), int(StatusFlags.AIRBORNE),
                                  int(StatusFlags.IN_CONTROL))
_FLAG_SETS = {value: StatusFlags(value) for value in range(64)}
"""Every combination of the flags, built once (IntFlag arithmetic is slow Python)."""


def status_flags(phase: AgentPhase, armed: bool, airborne: bool, commanding: bool,
                 in_control: bool) -> StatusFlags:
    """The flags a state says: armed and ``airborne`` as the vehicle reports them (or the
    agent flying it at altitude), IN_CONTROL while commanding in GUIDED/OFFBOARD, and
    FLOCKING, PILOT_OVERRIDE, LANDING from the phase."""
    flags = _PHASE_FLAGS.get(phase, 0)
    if armed:
        flags |= _ARMED
    if airborne or (phase in COMMANDING and phase is not AgentPhase.TAKING_OFF):
        flags |= _AIRBORNE
    if commanding and in_control:
        flags |= _IN_CONTROL
    return _FLAG_SETS[flags]


class StatePublisher:
    """Publishes one agent's states under its sysid, numbered by a wrapping sequence."""

    def __init__(self, member: Member, sysid: int, stats: AgentStats, log: AgentLog) -> None:
        self.member = member
        self.sysid = sysid
        self.stats = stats
        self.log = log
        self._seq = 0
        self._modes: dict[str, str] = {}  # mode name -> as sent

    def record(self, time: float, position: np.ndarray, velocity: np.ndarray,
               flags: StatusFlags, flavour: str, mode: str) -> StateRecord:
        """The next state: ENU position (m) and velocity (m/s) measured at UNIX ``time``;
        the mode name reduced to printable ASCII of at most 8 characters."""
        sent = self._modes.get(mode)
        if sent is None:
            if len(self._modes) > 64:  # a vehicle reporting ever new modes
                self._modes.clear()
            sent = self._modes[mode] = "".join(ch for ch in mode
                                               if 32 <= ord(ch) < 127)[:MODE_LENGTH]
        record = StateRecord(
            sysid=self.sysid, seq=self._seq, time=float(time),
            position=tuple(np.asarray(position, dtype=float).tolist()),  # type: ignore[arg-type]
            velocity=tuple(np.asarray(velocity, dtype=float).tolist()),  # type: ignore[arg-type]
            flags=flags, flavour=FLAVOURS.get(flavour, Flavour.UNKNOWN), mode=sent)
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return record

    def publish(self, record: StateRecord,
                centroid: tuple[tuple[float, float, float], float] | None = None) -> bool:
        """Put ``record`` on the bus, with the agreed-centroid record ``centroid`` (offset
        ENU m, degree) attached if given; False (counted, warned) if it could not be sent."""
        try:
            self.member.publish(record, None if centroid is None else
                                CentroidRecord(record.seq, centroid[0], centroid[1]))
        except (ValueError, RuntimeError) as exc:
            self.stats.errors += 1
            self.log.every("publish", 5.0, "state not published: %s", exc)
            return False
        self.stats.published += 1
        return True

    def close(self) -> None:
        """Leave the swarm (the liveliness token goes)."""
        self.member.close()
