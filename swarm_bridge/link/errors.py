"""Typed link errors: each names what failed, the MAVLink result and the vehicle's sysid.

Like MAVSDK's ``ActionError(result, "arm()")``, a refused command is an exception the
caller cannot silently ignore.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink


def command_name(command: int) -> str:
    """``MAV_CMD_...`` name of a command id (or ``MAV_CMD(<id>)`` when unknown)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD({command})"


def result_name(result: int) -> str:
    """``MAV_RESULT_...`` name of a COMMAND_ACK result."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT({result})"


class LinkError(RuntimeError):
    """Something on the MAVLink link failed (connection, command, parameter)."""


class ConnectError(LinkError):
    """The connection string could not be opened, or no autopilot heartbeat arrived."""


class CommandRejected(LinkError):  # noqa: N818 (the name MAVSDK users expect)
    """A COMMAND_ACK refused a command (DENIED, UNSUPPORTED, TEMPORARILY_REJECTED, FAILED, ...).

    Attributes: ``command`` (MAV_CMD id), ``result`` (MAV_RESULT), ``sysid`` (vehicle).
    """

    def __init__(self, command: int, result: int, sysid: int, detail: str = "") -> None:
        self.command = command
        self.result = result
        self.sysid = sysid
        extra = f" ({detail})" if detail else ""
        super().__init__(
            f"{command_name(command)} refused by vehicle {sysid}: {result_name(result)}{extra}"
        )


class CommandTimeout(LinkError):  # noqa: N818
    """No final COMMAND_ACK arrived for a command after every retry."""

    def __init__(self, command: int, sysid: int, attempts: int, timeout: float) -> None:
        self.command = command
        self.sysid = sysid
        self.attempts = attempts
        super().__init__(
            f"{command_name(command)}: no COMMAND_ACK from vehicle {sysid} after "
            f"{attempts} attempt(s) of {timeout:g} s"
        )


class ParamError(LinkError):
    """A parameter read/set got no PARAM_VALUE, or the vehicle kept another value."""

    def __init__(self, name: str, sysid: int, detail: str) -> None:
        self.name = name
        self.sysid = sysid
        super().__init__(f"parameter {name} on vehicle {sysid}: {detail}")
