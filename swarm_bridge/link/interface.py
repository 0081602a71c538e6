"""The interface the agent needs from a MAVLink session with one autopilot.

:class:`~swarm_bridge.link.MavlinkLink` implements it over pymavlink; the agent takes any
object with these members (tests pass a small fake), so it never opens a socket itself.
Every request returns at once with a pending object that a later :meth:`poll` completes.
Frames: setpoints in MAVLink LOCAL_NED (m/s^2; m/s for a brake) or GLOBAL_INT (deg, m AMSL,
NED m/s); telemetry in SI (see :mod:`swarm_bridge.frames`); times: ``fix_time`` UNIX epoch s,
ages in s.
"""

from __future__ import annotations

from collections import deque
from typing import Protocol, runtime_checkable

import numpy as np

from swarm_bridge.frames import GlobalFix
from swarm_bridge.link.health import VehicleHealth
from swarm_bridge.link.session import PendingCommand, PendingParam, Vector3


@runtime_checkable
class AutopilotLink(Protocol):
    """A non-blocking session with one autopilot, driven by :meth:`poll`."""

    connection: str
    """Where the autopilot is (a pymavlink connection string), for messages."""
    autopilot: int | None
    """HEARTBEAT.autopilot (MAV_AUTOPILOT) once heard."""
    flavour: str
    """``ardupilot``, ``px4`` or ``unknown`` (:mod:`swarm_bridge.link.modes`)."""
    armed: bool
    landed_state: int
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE)."""
    fix: GlobalFix | None
    """The last valid GLOBAL_POSITION_INT, its velocity the rate of its position
    (:mod:`swarm_bridge.link.velocity`)."""
    fix_time: float | None
    """UNIX time (s) at which ``fix`` was measured."""
    statustext: deque[str]
    """The autopilot's latest STATUSTEXT lines, oldest first."""
    health: VehicleHealth
    """The latest SYS_STATUS, EKF_STATUS_REPORT and GPS_RAW_INT readiness fields."""

    @property
    def sysid(self) -> int | None:
        """The autopilot's system id, once its heartbeat was heard."""

    @property
    def reboots(self) -> int:
        """How many times the autopilot's boot clock was seen to restart (a reboot)."""

    @property
    def connected(self) -> bool:
        """An autopilot heartbeat arrived recently."""

    @property
    def mode(self) -> str:
        """The flight mode's name from the last heartbeat ('' before any)."""

    @property
    def in_control_mode(self) -> bool:
        """The vehicle is in GUIDED (ArduPilot) / OFFBOARD (PX4)."""

    @property
    def airborne(self) -> bool:
        """Armed and in the air, taking off or landing."""

    def fix_age(self) -> float:
        """Seconds since the last valid fix (inf before any)."""

    def poll(self) -> int:
        """Handle what arrived, send what is due; never blocks."""

    def set_mode(self, name: str) -> PendingCommand:
        """MAV_CMD_DO_SET_MODE to a named mode of this flavour."""

    def arm(self, arm: bool = True) -> PendingCommand:
        """MAV_CMD_COMPONENT_ARM_DISARM."""

    def takeoff(self, altitude: float) -> PendingCommand:
        """MAV_CMD_NAV_TAKEOFF to ``altitude`` m above home."""

    def land(self) -> PendingCommand:
        """MAV_CMD_NAV_LAND where the vehicle is."""

    def request_interval(self, message_id: int, rate: float | None) -> PendingCommand:
        """MAV_CMD_SET_MESSAGE_INTERVAL: stream ``message_id`` at ``rate`` Hz (0: off;
        None: the autopilot's default)."""

    def param_read(self, name: str) -> PendingParam:
        """PARAM_REQUEST_READ by name."""

    def param_set(self, name: str, value: float, param_type: int = ...) -> PendingParam:
        """PARAM_SET; done when the vehicle echoes the value."""

    def send_accel_ned(self, accel_ned: Vector3) -> None:
        """One acceleration setpoint (3,) m/s^2 NED (an array or three floats);
        ``ValueError`` if not finite."""

    def send_velocity_ned(self, velocity_ned: np.ndarray) -> None:
        """One velocity-only setpoint (3,) m/s NED, held by the autopilot's own velocity
        loop; ``ValueError`` if not finite."""

    def send_global_target(self, point: tuple[float, float, float], velocity_ned: np.ndarray,
                           accel_ned: np.ndarray) -> None:
        """One SET_POSITION_TARGET_GLOBAL_INT: position ``point`` (lat deg, lon deg, alt m
        AMSL), velocity (3,) m/s and acceleration feed-forward (3,) m/s^2, NED;
        ``ValueError`` if not finite."""

    def close(self) -> None:
        """Close the session (idempotent, never raises)."""
