"""The mission executor: which item is flown, what the vehicle should do, when it is done.

:class:`MissionExecutor` reads the stored :class:`~vehicle_sim.mission.protocol.Mission`
and, each :meth:`MissionExecutor.update`, the vehicle's :class:`VehicleState`; it returns
an :class:`Action` for the flight mode to fly and a list of :class:`Event` to report
(MISSION_CURRENT changes, MISSION_ITEM_REACHED, STATUSTEXTs, mission end). It knows no
MAVLink transport, physics or controller.

Frames: positions are local NED metres relative to ``home``, which is also the
LOCAL_POSITION_NED origin; global items go through WGS-84 (pymap3d). Items flown:
NAV_TAKEOFF, NAV_WAYPOINT (param1 hold s, param2 acceptance radius m), NAV_LOITER_TIME
(param1 s), NAV_LOITER_UNLIM, NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED (param2 m/s),
DO_JUMP (param1 target, param2 repeats, -1 for ever).

End of mission (ArduCopter ``ModeAuto::exit_mission``; PX4 ``MissionBase``): ArduPilot
holds position in AUTO when airborne and disarms when landed; PX4 loiters ("Mission
finished, loitering") or reports "Mission finished, landed".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission.items import GLOBAL_FRAMES, RELATIVE_ALT_FRAMES, MissionItem
from vehicle_sim.mission.protocol import MISSION, Mission

Vec3 = tuple[float, float, float]

NAV_COMMANDS = frozenset((
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF,
))
_NAMES = {
    mavlink.MAV_CMD_NAV_WAYPOINT: "WP", mavlink.MAV_CMD_NAV_LOITER_UNLIM: "LoitUnlim",
    mavlink.MAV_CMD_NAV_LOITER_TIME: "LoitTime", mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL",
    mavlink.MAV_CMD_NAV_LAND: "Land", mavlink.MAV_CMD_NAV_TAKEOFF: "Takeoff",
    mavlink.MAV_CMD_DO_JUMP: "Jump", mavlink.MAV_CMD_DO_CHANGE_SPEED: "ChangeSpeed",
}


class HomeLike(Protocol):
    """WGS-84 home: ``lat``/``lon`` deg, ``alt`` AMSL m."""

    lat: float
    lon: float
    alt: float


@dataclass(frozen=True)
class VehicleState:
    """What the executor reads: NED position (m) and velocity (m/s) from home, flags."""

    pos: Vec3
    vel: Vec3
    armed: bool
    landed: bool


@dataclass(frozen=True)
class Action:
    """What the flight mode should fly now.

    kind : ``idle`` (on the ground, nothing to do), ``takeoff`` (climb to ``target``),
        ``goto`` (fly to ``target``), ``hold`` (hold ``target``), ``land`` (descend at
        the target's north/east), ``rtl`` (the flavour's return to launch).
    target : NED position, m (None for ``idle`` and ``rtl``).
    speed : horizontal speed limit, m/s (None: the mode's cruise speed).
    """

    kind: str
    target: Vec3 | None = None
    speed: float | None = None


@dataclass(frozen=True)
class Event:
    """``current`` (new MISSION_CURRENT seq), ``reached`` (MISSION_ITEM_REACHED seq),
    ``text`` (a STATUSTEXT), ``finished`` (mission done), ``disarm`` (ArduPilot: landed
    at the end of the mission)."""

    kind: str
    seq: int = 0
    text: str = ""


@dataclass(frozen=True)
class ExecutorPolicy:
    """One autopilot's mission execution.

    first_seq : first flown item (ArduPilot 1: item 0 is home).
    default_radius : acceptance radius when param2 is 0, m (WPNAV_RADIUS / NAV_ACC_RAD).
    takeoff_tol : takeoff done within this much of its altitude, m.
    zero_latlon_is_here : ArduPilot's lat = lon = 0 meaning "here".
    texts : ArduPilot's "Mission: N WP" / "Reached command #N" STATUSTEXTs.
    disarm_at_end : ArduPilot disarms when the mission ends on the ground.
    climb_first : PX4 takes off, when landed, to a navigation item's altitude before it
        flies there (ArduCopter refuses AUTO on the ground without a NAV_TAKEOFF instead).
    needs_takeoff_text : ArduCopter's refusal of AUTO, armed on the ground, when the first
        navigation item is not a NAV_TAKEOFF ('' if not refused).
    no_mission_text : PX4's refusal of AUTO.MISSION without a mission ('' if allowed).
    """

    first_seq: int
    default_radius: float
    takeoff_tol: float
    zero_latlon_is_here: bool
    texts: bool
    disarm_at_end: bool
    climb_first: bool
    needs_takeoff_text: str
    no_mission_text: str


ARDUPILOT_EXECUTION = ExecutorPolicy(first_seq=1, default_radius=2.0, takeoff_tol=0.5,
                                     zero_latlon_is_here=True, texts=True, disarm_at_end=True,
                                     climb_first=False,
                                     needs_takeoff_text="Auto: Missing Takeoff Cmd",
                                     no_mission_text="")
PX4_EXECUTION = ExecutorPolicy(first_seq=0, default_radius=2.0, takeoff_tol=0.5,
                               zero_latlon_is_here=False, texts=False, disarm_at_end=False,
                               climb_first=True, needs_takeoff_text="",
                               no_mission_text="Switching to Mission is currently not available")

# more items than this without a navigation command between them: a DO_JUMP loop
_MAX_DO_STEPS = 64


@dataclass
class _Leg:
    """The navigation item being flown and its progress."""

    seq: int
    item: MissionItem
    target: Vec3
    arrived_at: float | None = None
    reached_sent: bool = False


@dataclass
class MissionExecutor:
    """Flies a :class:`Mission` (see the module docstring).

    state : ``MISSION_STATE`` for MISSION_CURRENT (NO_MISSION, NOT_STARTED, ACTIVE,
    COMPLETE).
    """

    mission: Mission
    home: HomeLike
    policy: ExecutorPolicy
    speed: float | None = None
    state: int = mavlink.MISSION_STATE_NOT_STARTED
    _leg: _Leg | None = None
    _jumps: dict[int, int] = field(default_factory=dict)
    _version: int = -1
    _hold: Vec3 | None = None

    # ------------------------------------------------------------------ queries
    @property
    def items(self) -> list[MissionItem]:
        return self.mission.of(MISSION)

    @property
    def flown(self) -> int:
        """How many items can be flown (ArduPilot's home excluded)."""
        return max(len(self.items) - self.policy.first_seq, 0)

    def starts_with_takeoff(self) -> bool:
        """The first navigation item is a NAV_TAKEOFF (ArduCopter needs it to start landed)."""
        for item in self.items[self.policy.first_seq:]:
            if item.command in NAV_COMMANDS:
                return item.command == mavlink.MAV_CMD_NAV_TAKEOFF
        return False

    def entry_refusal(self, s: VehicleState) -> str | None:
        """Why the mission mode cannot be entered now (the autopilot's STATUSTEXT), or None."""
        p = self.policy
        if p.no_mission_text and self.flown == 0:
            return p.no_mission_text
        if p.needs_takeoff_text and s.armed and s.landed and not self.starts_with_takeoff():
            return p.needs_takeoff_text
        return None

    @property
    def finished(self) -> bool:
        return self.state == mavlink.MISSION_STATE_COMPLETE

    # ------------------------------------------------------------------ control
    def start(self, s: VehicleState) -> list[Event]:
        """Enter the mission mode: resume at the current item, or from the start when the
        mission was complete (ArduPilot's ``AP_Mission::resume``)."""
        if self.flown == 0:
            self.state = mavlink.MISSION_STATE_NO_MISSION
            return []
        if self.finished or self._version != self.mission.version:
            self._reset()
        self.state = mavlink.MISSION_STATE_ACTIVE
        return self._begin(max(self.mission.current, self.policy.first_seq), s, 0.0)

    def set_current(self, seq: int, s: VehicleState, now: float) -> list[Event]:
        """MISSION_SET_CURRENT while flying: fly ``seq`` next."""
        if not self.policy.first_seq <= seq < len(self.items):
            return []
        if self.state != mavlink.MISSION_STATE_ACTIVE:
            self.mission.current = seq
            return []
        return self._begin(seq, s, now)

    def update(self, s: VehicleState, now: float) -> tuple[Action, list[Event]]:
        """One step: the action to fly at ``now`` (s) and what happened."""
        events: list[Event] = []
        if self._version != self.mission.version and self.state == mavlink.MISSION_STATE_ACTIVE:
            events += self.start(s)
        leg = self._leg
        if self.state != mavlink.MISSION_STATE_ACTIVE or leg is None:
            return self._end_action(s), events
        if not s.armed:
            return Action("idle"), events
        action, done = self._fly(leg, s, now, events)
        if done:
            if self.policy.texts:
                events.append(Event("text", leg.seq, f"Reached command #{leg.seq}"))
            if not leg.reached_sent:
                events.append(Event("reached", leg.seq))
            events += self._begin(leg.seq + 1, s, now)
            if self.state != mavlink.MISSION_STATE_ACTIVE:
                return self._end_action(s), events
            action = self._fly(self._leg, s, now, events)[0] if self._leg else action
        return action, events

    # ------------------------------------------------------------------ internals
    def _reset(self) -> None:
        self._version = self.mission.version
        self._jumps.clear()
        self._leg = None
        self._hold = None
        self.speed = None
        self.mission.current = self.policy.first_seq

    def _begin(self, seq: int, s: VehicleState, now: float) -> list[Event]:
        """Run DO items from ``seq`` up to the next navigation item and start it."""
        self._version = self.mission.version
        events: list[Event] = []
        for _ in range(_MAX_DO_STEPS):
            if seq >= len(self.items):
                return events + self._finish(s)
            item = self.items[seq]
            if item.command in NAV_COMMANDS:
                self._leg = _Leg(seq, item, self._target(item, s))
                self.mission.current = seq
                events.append(Event("current", seq))
                if self.policy.texts:
                    events.append(Event("text", seq, f"Mission: {seq} {_NAMES[item.command]}"))
                return events
            seq = self._do(seq, item)
        events.append(Event("text", seq, "Mission: DO_JUMP loop, stopped"))
        return events + self._finish(s)

    def _do(self, seq: int, item: MissionItem) -> int:
        """Run one DO item; the next sequence to look at."""
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(item.param2) and item.param2 > 0.0:
                self.speed = item.param2
        elif item.command == mavlink.MAV_CMD_DO_JUMP:
            target, repeats = int(item.param1), int(item.param2)
            done = self._jumps.get(seq, 0)
            if self.policy.first_seq <= target < len(self.items) and target != seq and (
                    repeats < 0 or done < repeats):
                self._jumps[seq] = done + 1
                return target
        return seq + 1

    def _finish(self, s: VehicleState) -> list[Event]:
        self._leg = None
        self.state = mavlink.MISSION_STATE_COMPLETE
        self._hold = s.pos
        events = [Event("finished", self.mission.current)]
        if self.policy.disarm_at_end:
            if s.landed:
                events.append(Event("disarm", self.mission.current))
        else:
            text = "Mission finished, landed" if s.landed else "Mission finished, loitering"
            events.append(Event("text", self.mission.current, text))
        return events

    def _end_action(self, s: VehicleState) -> Action:
        if s.landed or not s.armed:
            return Action("idle")
        if self._hold is None:
            self._hold = s.pos
        return Action("hold", self._hold)

    def _target(self, item: MissionItem, s: VehicleState) -> Vec3:
        """The item's NED position (m from home); missing parts are the vehicle's own."""
        n, e, d = s.pos
        if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return n, e, -altitude(item, self.home)
        if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return 0.0, 0.0, d
        return item_position(item, self.home, s.pos, self.policy.zero_latlon_is_here)

    def _radius(self, item: MissionItem) -> float:
        r = item.param2
        return r if math.isfinite(r) and r > 0.0 else self.policy.default_radius

    def _fly(self, leg: _Leg, s: VehicleState, now: float,
             events: list[Event]) -> tuple[Action, bool]:
        """The action for ``leg`` and whether it is complete."""
        cmd = leg.item.command
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            done = not s.landed and -s.pos[2] >= -leg.target[2] - self.policy.takeoff_tol
            return Action("takeoff", leg.target, self.speed), done
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return Action("rtl", None, self.speed), s.landed
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return self._land(leg, s, now)
        if s.landed and self.policy.climb_first:
            return Action("takeoff", (s.pos[0], s.pos[1], leg.target[2]), self.speed), False
        if leg.arrived_at is None:
            if _dist(s.pos, leg.target) > self._radius(leg.item):
                return Action("goto", leg.target, self.speed), False
            leg.arrived_at = now
            if cmd != mavlink.MAV_CMD_NAV_WAYPOINT or _hold_time(leg.item) > 0.0:
                leg.reached_sent = True
                events.append(Event("reached", leg.seq))
        if cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            return Action("hold", leg.target, self.speed), False
        done = now - leg.arrived_at >= _hold_time(leg.item)
        return Action("hold", leg.target, self.speed), done

    def _land(self, leg: _Leg, s: VehicleState, now: float) -> tuple[Action, bool]:
        """Fly over the landing point at the present altitude, then descend there."""
        n, e, _ = leg.target
        if leg.arrived_at is None:
            if math.hypot(s.pos[0] - n, s.pos[1] - e) > self.policy.default_radius:
                return Action("goto", (n, e, s.pos[2]), self.speed), False
            leg.arrived_at = now
        return Action("land", (n, e, 0.0), self.speed), s.landed


def altitude(item: MissionItem, home: HomeLike) -> float:
    """The item's altitude above home, m (z is down in MAV_FRAME_LOCAL_NED; a frame without
    a position carries the altitude as is, as NAV_TAKEOFF's param7)."""
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        return -item.z
    if item.frame in RELATIVE_ALT_FRAMES or item.frame not in GLOBAL_FRAMES:
        return item.z
    return item.z - home.alt


def item_position(item: MissionItem, home: HomeLike, here: Vec3,
                  zero_is_here: bool = False) -> Vec3:
    """An item's NED position (m from ``home``). Parts it does not give are ``here``'s:
    all of it for a frame without a position, lat/lon (and altitude) given as 0 when
    ``zero_is_here`` (ArduPilot's ``loc_from_cmd``)."""
    n, e, d = here
    if item.frame in GLOBAL_FRAMES:
        if not (zero_is_here and item.x == 0 and item.y == 0):
            n, e, _ = pymap3d.geodetic2ned(item.lat, item.lon, home.alt, home.lat, home.lon,
                                           home.alt)
        return float(n), float(e), d if zero_is_here and item.z == 0.0 else -altitude(item, home)
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        x, y = item.local_xy
        return x, y, item.z
    if item.frame == mavlink.MAV_FRAME_LOCAL_ENU:
        x, y = item.local_xy
        return y, x, -item.z
    return n, e, d


def _dist(a: Vec3, b: Vec3) -> float:
    return math.dist(a, b)


def _hold_time(item: MissionItem) -> float:
    t = item.param1
    return t if math.isfinite(t) and t > 0.0 else 0.0
