"""A fake autopilot for unit tests: :class:`~swarm_bridge.link.interface.AutopilotLink`
without a socket.

The test sets the vehicle's state (flavour, mode, armed, landed state, fix). Each request
returns a real :class:`PendingCommand` / :class:`PendingParam`, answered at the next
:meth:`FakeLink.poll` like the real link's acks: accepted and applied by default (a mode
change changes the mode, ARM arms), refused with :meth:`FakeLink.refuse` (optionally with
the autopilot's STATUSTEXT), held back by an ``answer`` policy that returns None, or timed
out with :meth:`FakeLink.expire`. Sent setpoints' accelerations are kept in
``setpoints`` (NED m/s^2), the feed-forward form's whole setpoints in ``global_targets``,
velocity-only setpoints (brakes) in ``velocities`` (NED m/s).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.frames import GlobalFix, SwarmFrame
from swarm_bridge.link import CommandRejected, CommandTimeout, ParamError, modes
from swarm_bridge.link.health import VehicleHealth
from swarm_bridge.link.session import PendingCommand, PendingParam, message_interval

AUTOPILOTS = {modes.ARDUPILOT: modes.MAV_AUTOPILOT_ARDUPILOTMEGA,
              modes.PX4: modes.MAV_AUTOPILOT_PX4}
STARTING_MODE = {modes.ARDUPILOT: 0, modes.PX4: modes.px4_custom_mode(3)}  # STABILIZE, POSCTL
_FLYING = (mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF,
           mavlink.MAV_LANDED_STATE_LANDING)


class FakeLink:
    """One fake vehicle's link; ``sysid`` is heard at once."""

    def __init__(self, flavour: str = modes.ARDUPILOT, sysid: int = 5) -> None:
        self.connection = f"fake:{sysid}"
        self.heard_sysid: int | None = sysid
        self.autopilot: int | None = AUTOPILOTS.get(flavour, 8)
        self.flavour = flavour
        self.custom_mode = STARTING_MODE.get(flavour, 0)
        self.armed = False
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.fix: GlobalFix | None = None
        self.fix_time: float | None = None
        self.fix_received: float | None = None  # monotonic s
        self.statustext: deque[str] = deque(maxlen=20)
        self.health = VehicleHealth()
        self.is_connected = True
        self.reboots = 0
        """Reboots the link has seen (a test raises it to reboot the vehicle)."""
        self.params: dict[str, float] = {"GUID_OPTIONS": 0.0}
        self.requests: list[PendingCommand | PendingParam] = []
        self.setpoints: list[np.ndarray] = []
        """Every setpoint's acceleration (NED m/s^2), in either form."""
        self.global_targets: list[tuple[tuple[float, float, float], np.ndarray, np.ndarray]] = []
        """SET_POSITION_TARGET_GLOBAL_INT sent: ((lat, lon, alt AMSL), NED m/s, NED m/s^2)."""
        self.velocities: list[np.ndarray] = []
        """Every velocity-only setpoint (NED m/s), a brake."""
        self.answer: Callable[[PendingCommand], int | None] | None = None
        """A policy: MAV_RESULT for a command, None to keep it waiting (default: accept)."""
        self.mode_sticks = False
        """Accept DO_SET_MODE but keep the mode (a heartbeat that never shows the change)."""
        self.polls = 0
        self.closed = False
        self._refusals: dict[int, list[tuple[int, str]]] = {}

    # -- the interface -----------------------------------------------------------------
    @property
    def sysid(self) -> int | None:
        return self.heard_sysid

    @property
    def connected(self) -> bool:
        return self.is_connected

    @property
    def mode(self) -> str:
        return modes.mode_name(self.flavour, self.custom_mode)

    @property
    def in_control_mode(self) -> bool:
        return modes.is_control_mode(self.flavour, self.custom_mode)

    @property
    def airborne(self) -> bool:
        return self.armed and self.landed_state in _FLYING

    def fix_age(self) -> float:
        return math.inf if self.fix_received is None else time.monotonic() - self.fix_received

    def poll(self) -> int:
        self.polls += 1
        for pending in self.requests:
            if not pending.done:
                self._respond(pending)
        return 0

    def command(self, command: int, *params: float) -> PendingCommand:
        values = tuple(float(p) for p in params) + (0.0,) * (7 - len(params))
        pending = PendingCommand(command=command, params=values,  # type: ignore[arg-type]
                                 timeout=1.0, retries=0, queued=False, attempts=1)
        self.requests.append(pending)
        return pending

    def set_mode(self, name: str) -> PendingCommand:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, *modes.set_mode_params(self.flavour,
                                                                                name))

    def arm(self, arm: bool = True) -> PendingCommand:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def takeoff(self, altitude: float) -> PendingCommand:
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, altitude)

    def land(self) -> PendingCommand:
        return self.command(mavlink.MAV_CMD_NAV_LAND)

    def request_interval(self, message_id: int, rate: float | None) -> PendingCommand:
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id,
                            message_interval(rate))

    def param_read(self, name: str) -> PendingParam:
        pending = PendingParam(name=name, set_value=None, param_type=0, timeout=1.0,
                               retries=0, attempts=1)
        self.requests.append(pending)
        return pending

    def param_set(self, name: str, value: float,
                  param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> PendingParam:
        pending = PendingParam(name=name, set_value=float(value), param_type=param_type,
                               timeout=1.0, retries=0, attempts=1)
        self.requests.append(pending)
        return pending

    def send_accel_ned(self, accel_ned: np.ndarray) -> None:
        acc = np.asarray(accel_ned, dtype=float).reshape(3)
        if not np.all(np.isfinite(acc)):
            raise ValueError(f"non-finite acceleration setpoint {acc.tolist()}")
        self.setpoints.append(acc)

    def send_velocity_ned(self, velocity_ned: np.ndarray) -> None:
        vel = np.asarray(velocity_ned, dtype=float).reshape(3)
        if not np.all(np.isfinite(vel)):
            raise ValueError(f"non-finite velocity setpoint {vel.tolist()}")
        self.velocities.append(vel)

    def send_global_target(self, point: tuple[float, float, float], velocity_ned: np.ndarray,
                           accel_ned: np.ndarray) -> None:
        vel = np.asarray(velocity_ned, dtype=float).reshape(3)
        acc = np.asarray(accel_ned, dtype=float).reshape(3)
        if not (np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))
                and all(math.isfinite(v) for v in point)):
            raise ValueError(f"bad setpoint: point {point}, velocity {vel.tolist()}")
        self.global_targets.append((tuple(float(v) for v in point), vel, acc))
        self.setpoints.append(acc)

    def close(self) -> None:
        self.closed = True

    # -- for the tests -------------------------------------------------------------------
    def set_fix(self, frame: SwarmFrame, enu: tuple[float, float, float],
                vel_enu: tuple[float, float, float] = (0.0, 0.0, 0.0),
                at: float | None = None) -> None:
        """A fresh GLOBAL_POSITION_INT at ENU ``enu`` (m) moving ``vel_enu`` (m/s), measured
        at UNIX time ``at`` (default now); home is the swarm origin."""
        lat, lon, alt = frame.to_geodetic(np.array(enu, dtype=float))
        self.fix = GlobalFix(lat, lon, alt, enu[2],
                             np.array([vel_enu[1], vel_enu[0], -vel_enu[2]]), 1.0)
        self.fix_received = time.monotonic()
        self.fix_time = time.time() if at is None else at

    def fly(self, frame: SwarmFrame, enu: tuple[float, float, float], mode: str) -> None:
        """The vehicle already flying at ``enu`` in ``mode``."""
        self.armed = True
        self.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
        self.custom_mode = self.mode_number(mode)
        self.set_fix(frame, enu)

    def mode_number(self, name: str) -> int:
        """HEARTBEAT.custom_mode of a mode name of this flavour."""
        _, main, sub = modes.set_mode_params(self.flavour, name)
        if self.flavour == modes.PX4:
            return modes.px4_custom_mode(int(main), int(sub))
        return int(main)

    def refuse(self, command: int, result: int = mavlink.MAV_RESULT_DENIED, times: int = 1,
               text: str = "") -> None:
        """Refuse the next ``times`` requests of ``command`` with ``result``, each with the
        STATUSTEXT ``text`` (if any) just before its ack."""
        self._refusals.setdefault(command, []).extend([(result, text)] * times)

    def expire(self) -> None:
        """Every request still waiting times out (as after all its retries)."""
        for pending in self.requests:
            if pending.done:
                continue
            pending.done = True
            if isinstance(pending, PendingCommand):
                pending.error = CommandTimeout(pending.command, self.heard_sysid or 0, 1, 1.0)
            else:
                pending.error = ParamError(pending.name, self.heard_sysid or 0, "no PARAM_VALUE")

    def sent(self, command: int) -> list[PendingCommand]:
        """The requests of one command id, in the order sent."""
        return [p for p in self.requests if isinstance(p, PendingCommand)
                and p.command == command]

    def modes_asked(self) -> list[str]:
        """The names of every mode asked for with DO_SET_MODE."""
        out = []
        for pending in self.sent(mavlink.MAV_CMD_DO_SET_MODE):
            number = (modes.px4_custom_mode(int(pending.params[1]), int(pending.params[2]))
                      if self.flavour == modes.PX4 else int(pending.params[1]))
            out.append(modes.mode_name(self.flavour, number))
        return out

    # -- answering -----------------------------------------------------------------------
    def _respond(self, pending: PendingCommand | PendingParam) -> None:
        if isinstance(pending, PendingParam):
            self._respond_param(pending)
            return
        refusals = self._refusals.get(pending.command)
        if refusals:
            result, text = refusals.pop(0)
            if text:
                self.statustext.append(text)
        elif self.answer is not None:
            answered = self.answer(pending)
            if answered is None:
                return
            result = answered
        else:
            result = mavlink.MAV_RESULT_ACCEPTED
        pending.done = True
        pending.result = result
        if result != mavlink.MAV_RESULT_ACCEPTED:
            pending.error = CommandRejected(pending.command, result, self.heard_sysid or 0)
            return
        self._apply(pending)

    def _apply(self, pending: PendingCommand) -> None:
        p = pending.params
        if pending.command == mavlink.MAV_CMD_DO_SET_MODE and not self.mode_sticks:
            self.custom_mode = (modes.px4_custom_mode(int(p[1]), int(p[2]))
                                if self.flavour == modes.PX4 else int(p[1]))
        elif pending.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = p[0] == 1.0
            if not self.armed:
                self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND

    def _respond_param(self, pending: PendingParam) -> None:
        pending.done = True
        if pending.name not in self.params:
            pending.error = ParamError(pending.name, self.heard_sysid or 0, "no such parameter")
            return
        if pending.set_value is not None:
            self.params[pending.name] = pending.set_value
        pending.value = self.params[pending.name]
