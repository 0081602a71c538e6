"""The mission executor against a kinematic stand-in for a vehicle (no MAVLink, no physics).

The stand-in flies each :class:`Action` at a fixed speed: it is only there to close the
loop, so the tests check the executor's sequencing, events and end-of-mission behaviour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.mission import (
    ARDUPILOT_EXECUTION,
    PX4_EXECUTION,
    Action,
    Event,
    Mission,
    MissionExecutor,
    MissionItem,
    MissionService,
    VehicleState,
    home_item,
)
from vehicle_sim.mission.protocol import MISSION

HOME_LLA = (-35.363261, 149.165230, 584.0)
DT = 0.1  # s
SPEED = 5.0  # m/s of the stand-in


@dataclass
class Home:
    lat: float = HOME_LLA[0]
    lon: float = HOME_LLA[1]
    alt: float = HOME_LLA[2]


@dataclass
class StandIn:
    """Moves straight at SPEED toward what the action asks; lands at d = 0."""

    n: float = 0.0
    e: float = 0.0
    d: float = 0.0
    armed: bool = True
    landed: bool = True

    def state(self) -> VehicleState:
        return VehicleState((self.n, self.e, self.d), (0.0, 0.0, 0.0), self.armed, self.landed)

    def fly(self, a: Action) -> None:
        if a.kind == "idle":
            return
        if a.kind == "rtl":
            goal = (0.0, 0.0, self.d) if math.hypot(self.n, self.e) > 0.5 else (0.0, 0.0, 0.0)
        elif a.kind == "land":
            goal = (a.target[0], a.target[1], 0.0)
        else:
            goal = a.target
        step = min(a.speed or SPEED, SPEED) * DT
        delta = [g - p for g, p in zip(goal, (self.n, self.e, self.d), strict=True)]
        dist = math.hypot(*delta)
        k = 1.0 if dist <= step else step / dist
        self.n, self.e, self.d = (p + k * x for p, x in zip((self.n, self.e, self.d), delta,
                                                             strict=True))
        self.landed = self.d > -0.05 and a.kind in ("land", "rtl")


def item(seq: int, command: int, n: float = 0.0, e: float = 0.0, alt: float = 10.0,
         p1: float = 0.0, p2: float = 0.0) -> MissionItem:
    """An item at (n, e) metres from home, ``alt`` above home (local NED frame)."""
    return MissionItem(seq=seq, frame=mavlink.MAV_FRAME_LOCAL_NED, command=command,
                       param1=p1, param2=p2, x=round(n * 1e4), y=round(e * 1e4), z=-alt)


def run(exe: MissionExecutor, v: StandIn, seconds: float) -> tuple[list[Event], list[Action]]:
    """Fly for ``seconds`` (or until the mission finishes and the stand-in has landed)."""
    events = exe.start(v.state())
    actions: list[Action] = []
    t = 0.0
    while t < seconds:
        action, ev = exe.update(v.state(), t)
        events += ev
        actions.append(action)
        v.fly(action)
        if any(e.kind == "disarm" for e in ev):
            v.armed = False
        t += DT
    return events, actions


def _mission(items: list[MissionItem], first_home: bool) -> Mission:
    m = Mission()
    home = [MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT)]
    m.replace(MISSION, (home if first_home else []) + items, 1 if first_home else 0)
    return m


def _seq(events: list[Event], kind: str) -> list[int]:
    return [e.seq for e in events if e.kind == kind]


def test_ardupilot_takeoff_waypoints_land_then_disarm() -> None:
    items = [item(1, mavlink.MAV_CMD_NAV_TAKEOFF, alt=10),
             item(2, mavlink.MAV_CMD_NAV_WAYPOINT, 20, 0),
             item(3, mavlink.MAV_CMD_NAV_WAYPOINT, 20, 20),
             item(4, mavlink.MAV_CMD_NAV_LAND, 20, 20, alt=0)]
    exe = MissionExecutor(_mission(items, True), Home(), ARDUPILOT_EXECUTION)
    assert exe.starts_with_takeoff()
    v = StandIn()
    events, _ = run(exe, v, 60)
    assert _seq(events, "current") == [1, 2, 3, 4]
    assert _seq(events, "reached") == [1, 2, 3, 4]
    texts = [e.text for e in events if e.kind == "text"]
    assert "Mission: 2 WP" in texts and "Reached command #3" in texts
    assert [e.kind for e in events][-2:] == ["finished", "disarm"]
    assert math.hypot(v.n - 20, v.e - 20) < 2.5 and v.landed and exe.finished


def test_ardupilot_holds_in_auto_after_last_item_when_airborne() -> None:
    items = [item(1, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
             item(2, mavlink.MAV_CMD_NAV_WAYPOINT, 10, 0, alt=5)]
    exe = MissionExecutor(_mission(items, True), Home(), ARDUPILOT_EXECUTION)
    v = StandIn()
    events, actions = run(exe, v, 20)
    assert "disarm" not in [e.kind for e in events] and exe.finished
    assert actions[-1].kind == "hold" and v.armed and not v.landed


def test_px4_end_of_mission_loiters_with_its_text() -> None:
    items = [item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
             item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 10, 0, alt=5)]
    exe = MissionExecutor(_mission(items, False), Home(), PX4_EXECUTION)
    v = StandIn()
    events, actions = run(exe, v, 20)
    assert _seq(events, "reached") == [0, 1]
    assert "Mission finished, loitering" in [e.text for e in events]
    assert actions[-1].kind == "hold"


def test_hold_time_and_acceptance_radius() -> None:
    items = [item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
             item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 30, 0, alt=5, p1=3.0, p2=8.0),
             item(2, mavlink.MAV_CMD_NAV_LOITER_TIME, 30, 10, alt=5, p1=2.0)]
    exe = MissionExecutor(_mission(items, False), Home(), PX4_EXECUTION)
    v = StandIn()
    exe.start(v.state())
    t, reached_at, left_at, north_at_reach = 0.0, None, None, None
    while t < 40 and not exe.finished:
        action, ev = exe.update(v.state(), t)
        for e in ev:
            if e.kind == "reached" and e.seq == 1:
                reached_at, north_at_reach = t, v.n
            if e.kind == "current" and e.seq == 2:
                left_at = t
        v.fly(action)
        t += DT
    assert north_at_reach is not None and 21.5 < north_at_reach < 22.5  # 8 m radius
    assert left_at - reached_at >= 3.0 - 1e-9
    assert exe.finished


def test_do_jump_repeats_and_change_speed() -> None:
    items = [item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
             MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                         param1=1.0, param2=2.0, param3=-1.0),
             item(2, mavlink.MAV_CMD_NAV_WAYPOINT, 5, 0, alt=5),
             item(3, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, alt=5),
             MissionItem(4, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_JUMP,
                         param1=2.0, param2=2.0)]
    exe = MissionExecutor(_mission(items, False), Home(), PX4_EXECUTION)
    v = StandIn()
    events, actions = run(exe, v, 60)
    assert _seq(events, "current") == [0, 2, 3, 2, 3, 2, 3]
    assert all(a.speed == 2.0 for a in actions if a.kind == "goto")
    assert exe.finished


def test_do_jump_loop_without_navigation_stops() -> None:
    items = [MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_JUMP, param1=1,
                         param2=-1),
             MissionItem(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_JUMP, param1=0,
                         param2=-1)]
    exe = MissionExecutor(_mission(items, False), Home(), PX4_EXECUTION)
    events = exe.start(StandIn().state())
    assert exe.finished and any("loop" in e.text for e in events)


def test_rtl_item_lands_at_home() -> None:
    items = [item(1, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
             item(2, mavlink.MAV_CMD_NAV_WAYPOINT, 15, 5, alt=5),
             item(3, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    exe = MissionExecutor(_mission(items, True), Home(), ARDUPILOT_EXECUTION)
    v = StandIn()
    events, _ = run(exe, v, 60)
    assert _seq(events, "reached")[-1] == 3 and v.landed and math.hypot(v.n, v.e) < 1.0


def test_global_item_position() -> None:
    lat = HOME_LLA[0] + 100.0 / 111_000.0
    g = MissionItem(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                    x=round(lat * 1e7), y=round(HOME_LLA[1] * 1e7), z=12.0)
    exe = MissionExecutor(_mission([g], True), Home(), ARDUPILOT_EXECUTION)
    v = StandIn(d=-12.0, landed=False)
    exe.start(v.state())
    action, _ = exe.update(v.state(), 0.0)
    n, e, d = action.target
    assert abs(n - 100.0) < 1.0 and abs(e) < 0.1 and d == -12.0


def test_disarmed_vehicle_waits_and_set_current_restarts_leg() -> None:
    items = [item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
             item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 10, 0, alt=5),
             item(2, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 10, alt=5)]
    exe = MissionExecutor(_mission(items, False), Home(), PX4_EXECUTION)
    v = StandIn(armed=False)
    exe.start(v.state())
    assert exe.update(v.state(), 0.0)[0].kind == "idle"
    events = exe.set_current(2, v.state(), 0.0)
    assert _seq(events, "current") == [2] and exe.mission.current == 2


def test_new_mission_restarts_from_first_item() -> None:
    m = _mission([item(0, mavlink.MAV_CMD_NAV_TAKEOFF, alt=5),
                  item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 10, 0, alt=5)], False)
    exe = MissionExecutor(m, Home(), PX4_EXECUTION)
    v = StandIn()
    run(exe, v, 20)
    assert exe.finished
    m.replace(MISSION, [item(0, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 10, alt=5)])
    events = exe.start(v.state())
    assert _seq(events, "current") == [0] and not exe.finished


def test_service_reports_current_reached_and_disarms_at_ardupilot_end() -> None:
    sent, texts, disarms = [], [], []
    svc = MissionService("ardupilot", Home, sent.append, lambda t, s: texts.append(t),
                         disarm=disarms.append)
    assert not svc.ready() and svc.protocol.count() == 1  # home only
    mission = svc.protocol.mission
    mission.replace(MISSION, [home_item(Home()), item(1, mavlink.MAV_CMD_NAV_TAKEOFF, alt=3),
                              item(2, mavlink.MAV_CMD_NAV_LAND, alt=0)], 1)
    assert svc.ready() and svc.entry_refusal(StandIn().state()) is None
    v = StandIn()
    svc.start(v.state())
    t = 0.0
    while t < 30 and not disarms:
        v.fly(svc.step(v.state(), t))
        t += DT
    kinds = [m.get_type() for m in sent]
    assert kinds.count("MISSION_ITEM_REACHED") == 2 and "MISSION_CURRENT" in kinds
    assert disarms == ["mission complete"] and "Mission: 1 Takeoff" in texts
    svc.stop()
    assert svc.mission_current().mission_state == mavlink.MISSION_STATE_COMPLETE


def test_px4_climbs_first_when_the_mission_starts_with_a_waypoint() -> None:
    items = [item(0, mavlink.MAV_CMD_NAV_WAYPOINT, 10, 0, alt=6)]
    exe = MissionExecutor(_mission(items, False), Home(), PX4_EXECUTION)
    v = StandIn()
    exe.start(v.state())
    action, _ = exe.update(v.state(), 0.0)
    assert action.kind == "takeoff" and action.target == (0.0, 0.0, -6.0)


def test_entry_refusals() -> None:
    ap = MissionExecutor(_mission([item(1, mavlink.MAV_CMD_NAV_WAYPOINT, 5, 0)], True), Home(),
                         ARDUPILOT_EXECUTION)
    assert ap.entry_refusal(StandIn().state()) == "Auto: Missing Takeoff Cmd"
    assert ap.entry_refusal(StandIn(landed=False, d=-5).state()) is None
    px = MissionExecutor(Mission(), Home(), PX4_EXECUTION)
    assert px.entry_refusal(StandIn().state()) == "Switching to Mission is currently not available"
