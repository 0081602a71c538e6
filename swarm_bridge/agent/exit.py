"""Giving the vehicle back: the exit procedure when the agent stops, and a swarm ``land``.

- :class:`ExitProcedure` (SIGINT, SIGTERM, a failure): stop commanding and leave the
  vehicle hovering (ArduPilot BRAKE, else LOITER; PX4 HOLD) or landing
  (``agent.exit_action = "land"``); a vehicle on the ground is disarmed instead. Nothing
  is asked of a vehicle that is disarmed, landing, or that a pilot has taken.
- :class:`Landing` (the swarm command ``land``): LAND mode, else MAV_CMD_NAV_LAND.

Both only send requests and look at their acks; nothing here blocks.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.link import PendingCommand
from swarm_bridge.link import modes as link_modes
from swarm_bridge.link.interface import AutopilotLink

_LEFT_ALONE = frozenset({AgentPhase.PILOT, AgentPhase.LANDING, AgentPhase.DONE})


def exit_modes(flavour: str, exit_action: str) -> list[str]:
    """The exit modes to try in order: LAND, or the flavour's hover (BRAKE then LOITER;
    HOLD)."""
    if exit_action == "land":
        return ["LAND"]
    return ["BRAKE", "LOITER"] if flavour == link_modes.ARDUPILOT else ["HOLD"]


class ExitProcedure:
    """Leaves the vehicle safe; :meth:`begin`, then :meth:`waiting` until False, then
    :meth:`report`."""

    def __init__(self, link: AutopilotLink, exit_action: str, log: AgentLog) -> None:
        self.link = link
        self.exit_action = exit_action
        self.log = log
        self.begun = False
        """The agent stopped commanding (whether or not a request was needed)."""
        self.mode = ""
        """The exit mode asked for ("disarmed" on the ground; '' when none was needed)."""
        self._requests: list[PendingCommand] = []
        self._fallbacks: list[str] = []

    @property
    def requested(self) -> bool:
        """A request was sent to the vehicle."""
        return bool(self._requests)

    def begin(self, why: str, phase: AgentPhase) -> None:
        """Stop commanding; ask for the exit mode unless already asked or not needed."""
        self.begun = True
        link = self.link
        if self._requests or not link.armed or link.sysid is None or phase in _LEFT_ALONE:
            return
        if link.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
            self.log.info("%s: on the ground, disarming", why)
            self.mode = "disarmed"
            self._requests.append(link.arm(False))
            return
        names = exit_modes(link.flavour, self.exit_action)
        self.log.info("%s: leaving the vehicle in %s", why, names[0])
        self.mode = names[0]
        self._fallbacks = names[1:]
        self._requests.append(link.set_mode(names[0]))

    def waiting(self) -> bool:
        """Advance the request (a refused mode moves to the next one); True while an ack
        is awaited."""
        if not self._requests:
            return False
        pending = self._requests[-1]
        if not pending.done:
            return True
        if pending.error is not None and self._fallbacks:
            name = self._fallbacks.pop(0)
            self.log.warning("%s; trying %s", pending.error, name)
            self.mode = name
            self._requests.append(self.link.set_mode(name))
            return True
        return False

    @property
    def left_safe(self) -> bool:
        """The vehicle accepted the last exit request."""
        return bool(self._requests) and self._requests[-1].ok

    def report(self) -> None:
        """Log how the vehicle was left."""
        if not self._requests:
            return
        pending = self._requests[-1]
        if pending.ok:
            self.log.info("vehicle left in %s", self.mode)
        else:
            self.log.error("could not leave the vehicle in %s (%s): it keeps its mode; with no "
                           "setpoints ArduPilot stops after GUID_TIMEOUT, PX4 fails over after "
                           "COM_OF_LOSS_T", self.mode,
                           pending.error or "no ack before the shutdown timeout")


class Landing:
    """The swarm's ``land``: LAND mode; if refused, MAV_CMD_NAV_LAND once."""

    def __init__(self, link: AutopilotLink, log: AgentLog) -> None:
        self.link = link
        self.log = log
        self._pending = link.set_mode("LAND")
        self._fallback = False

    def landed(self) -> bool:
        """Advance the request; True once the vehicle is disarmed (landed)."""
        pending = self._pending
        if pending.done and pending.error is not None:
            if not self._fallback:
                self.log.warning("%s; trying MAV_CMD_NAV_LAND", pending.error)
                self._fallback = True
                self._pending = self.link.land()
            else:
                self.log.every("land", 5.0, "%s: the vehicle did not accept LAND",
                               pending.error)
        return not self.link.armed
