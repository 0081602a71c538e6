"""One vehicle's missions: the transfer protocol and the executor behind one small facade.

:class:`MissionService` is what a vehicle holds. It routes mission messages to the
protocol, flies the executor for the mission flight mode (ArduPilot AUTO, PX4
AUTO.MISSION) and turns the executor's events into MAVLink: MISSION_CURRENT on a change,
MISSION_ITEM_REACHED, STATUSTEXT, and a disarm request at ArduPilot's mission end. It
knows the vehicle only through callables.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission.executor import (
    ARDUPILOT_EXECUTION,
    PX4_EXECUTION,
    Action,
    Event,
    HomeLike,
    MissionExecutor,
    VehicleState,
)
from vehicle_sim.mission.items import DEG_E7, MissionItem
from vehicle_sim.mission.protocol import ARDUPILOT_TRANSFER, PX4_TRANSFER, MissionProtocol

POLICIES = {"ardupilot": (ARDUPILOT_TRANSFER, ARDUPILOT_EXECUTION),
            "px4": (PX4_TRANSFER, PX4_EXECUTION)}


def home_item(home: HomeLike) -> MissionItem:
    """Home as ArduPilot's mission item 0: a NAV_WAYPOINT in MAV_FRAME_GLOBAL (AMSL)."""
    return MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL,
                       command=mavlink.MAV_CMD_NAV_WAYPOINT, x=round(home.lat * DEG_E7),
                       y=round(home.lon * DEG_E7), z=home.alt)


class MissionService:
    """Missions of one vehicle.

    Parameters
    ----------
    flavour : ``"ardupilot"`` or ``"px4"``.
    home : the vehicle's home (read each time: it may move).
    send : sends one pymavlink message object.
    statustext : sends a STATUSTEXT (text, severity).
    guided : ArduPilot guided MISSION_ITEM (``current`` 2/3): True when taken.
    disarm : called with a reason when ArduPilot's mission ends on the ground.
    """

    def __init__(self, flavour: str, home: Callable[[], HomeLike], send: Callable[[Any], None],
                 statustext: Callable[[str, int], None],
                 guided: Callable[[MissionItem], bool] | None = None,
                 disarm: Callable[[str], None] | None = None) -> None:
        transfer, execution = POLICIES[flavour]
        self._send = send
        self._text = statustext
        self._disarm = disarm
        self._state: VehicleState | None = None
        self.now = 0.0
        self.protocol = MissionProtocol(transfer, send, statustext, lambda: home_item(home()),
                                        guided=guided, set_current=self._set_current)
        self.executor = MissionExecutor(self.protocol.mission, _LiveHome(home), execution)

    # ------------------------------------------------------------------ messages
    def handle(self, msg: Any, now: float) -> bool:
        """A mission message: handled (True), or not a mission message (False)."""
        self.now = now
        return self.protocol.handle(msg, now)

    @property
    def busy(self) -> bool:
        """A transfer is under way."""
        return self.protocol.transfer is not None

    def update(self, now: float) -> None:
        """Transfer re-requests and timeouts."""
        self.now = now
        if self.protocol.transfer is not None:
            self.protocol.update(now)

    def mission_current(self) -> Any:
        """MISSION_CURRENT for the telemetry stream."""
        return self.protocol.mission_current()

    def write_home(self) -> None:
        """ArduPilot writes home to mission item 0 on arming."""
        self.protocol.write_home()

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (MAV_CMD_DO_SET_MISSION_CURRENT, PX4's
        MISSION_START first item); flown next when the mission mode runs. False when
        ``seq`` is not in the mission."""
        return self.protocol.set_current(seq)

    # ------------------------------------------------------------------ flying
    def ready(self) -> bool:
        """The mission has items to fly."""
        return self.executor.flown > 0

    @property
    def running(self) -> bool:
        """The mission is being flown (MISSION_STATE_ACTIVE)."""
        return self.executor.state == mavlink.MISSION_STATE_ACTIVE

    def entry_refusal(self, state: VehicleState) -> str | None:
        """Why the mission mode cannot be entered now (STATUSTEXT), or None."""
        return self.executor.entry_refusal(state)

    def start(self, state: VehicleState) -> None:
        """The mission mode was entered."""
        self._state = state
        self.protocol.mission_mode = 1
        events = self.executor.start(state)
        self.protocol.mission_state = self.executor.state
        self._emit(events)

    def stop(self) -> None:
        """The mission mode was left (the mission pauses at its current item)."""
        self.protocol.mission_mode = 0
        if self.executor.state == mavlink.MISSION_STATE_ACTIVE:
            self.protocol.mission_state = mavlink.MISSION_STATE_PAUSED

    def step(self, state: VehicleState, now: float) -> Action:
        """What the mission mode should fly now (NED, see :class:`Action`)."""
        self._state = state
        self.now = now
        action, events = self.executor.update(state, now)
        self.protocol.mission_state = self.executor.state
        self._emit(events)
        return action

    def _set_current(self, seq: int) -> bool:
        if self._state is None or self.protocol.mission_mode == 0:
            return True
        self._emit(self.executor.set_current(seq, self._state, self.now))
        return True

    def _emit(self, events: list[Event]) -> None:
        for e in events:
            if e.kind == "current":
                self._send(self.protocol.mission_current(e.seq))
            elif e.kind == "reached":
                self._send(mavlink.MAVLink_mission_item_reached_message(e.seq))
            elif e.kind == "text":
                self._text(e.text, mavlink.MAV_SEVERITY_INFO)
            elif e.kind == "disarm" and self._disarm is not None:
                self._disarm("mission complete")


class _LiveHome:
    """The vehicle's home, read at each use."""

    def __init__(self, home: Callable[[], HomeLike]) -> None:
        self._home = home

    @property
    def lat(self) -> float:
        return self._home().lat

    @property
    def lon(self) -> float:
        return self._home().lon

    @property
    def alt(self) -> float:
        return self._home().alt
