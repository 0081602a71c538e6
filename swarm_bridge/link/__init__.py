"""The MAVLink session with one autopilot (connection, heartbeat, flavour, commands).

See :mod:`swarm_bridge.link.session`. Errors are typed (:class:`CommandRejected` names
the command, the MAV_RESULT and the sysid, like MAVSDK's ``ActionError``).
"""

from swarm_bridge.link.errors import (
    CommandRejected,
    CommandTimeout,
    ConnectError,
    LinkError,
    ParamError,
)
from swarm_bridge.link.session import (
    ACCEL_TYPE_MASK,
    MavlinkLink,
    PendingCommand,
    PendingParam,
)

__all__ = [
    "ACCEL_TYPE_MASK",
    "CommandRejected",
    "CommandTimeout",
    "ConnectError",
    "LinkError",
    "MavlinkLink",
    "ParamError",
    "PendingCommand",
    "PendingParam",
]
