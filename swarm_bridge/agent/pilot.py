"""Noticing that someone else flies the vehicle: a pilot, a GCS or a failsafe."""

from __future__ import annotations

from swarm_bridge.link import modes as link_modes
from swarm_bridge.link.interface import AutopilotLink


class PilotWatch:
    """Once the vehicle is in GUIDED / OFFBOARD under the agent, any other mode, or a disarm
    after it was seen armed, means it is no longer the agent's to fly."""

    def __init__(self) -> None:
        self._seen_armed = False

    def taken(self, link: AutopilotLink) -> str | None:
        """Why the vehicle is no longer the agent's, or None while it still is."""
        if link.armed:
            self._seen_armed = True
        if not link.in_control_mode:
            return (f"the vehicle left {link_modes.control_mode_name(link.flavour)} "
                    f"(now {link.mode}): a pilot, GCS or failsafe has it")
        if self._seen_armed and not link.armed:
            return "the vehicle was disarmed by someone else"
        return None
