"""The ``[mavlink]`` section: MAVLink 2 signing of the agent's link to its autopilot.

It sits with the keys (``swarm-bridge keys init`` writes ``mavlink-<sysid>.key``). The key
file is read, and a malformed one refused naming it, by the loader's cross-field rules;
:class:`~swarm_bridge.link.session.MavlinkLink` signs with it.
"""

from __future__ import annotations

from swarm_bridge.section import Section


class MavlinkConfig(Section):
    """Signing of the link (DESIGN section 5)."""

    # file with the 32-byte signing key as 64 hex characters; "" for none. The last
    # timestamp used is kept in FILE.timestamp
    signing_key: str = ""
