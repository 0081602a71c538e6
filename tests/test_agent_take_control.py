"""Taking control per autopilot (ArduPilot, PX4) on a fake link: the steps in order, the
requests each sends, when setpoints may flow, refusals raising the link's typed errors."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pytest
from fake_link import FakeLink
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.logs import AgentLog
from swarm_bridge.agent.take_control import (
    ArduPilotTakeControl,
    Px4TakeControl,
    Step,
    TakeControl,
    TakeControlError,
    take_control_for,
)
from swarm_bridge.config import load_config
from swarm_bridge.frames import SwarmFrame
from swarm_bridge.link import CommandRejected, CommandTimeout, modes

ALT = 10.0
GROUND = np.zeros(3)
AT_ALTITUDE = np.array([0.0, 0.0, ALT])
T0 = 1.0e9  # s, UNIX
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
MODE = mavlink.MAV_CMD_DO_SET_MODE
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF


def setup(flavour: str, **overrides: Any) -> tuple[TakeControl, FakeLink]:
    values = {"swarm.altitude": ALT, "agent.command_timeout": 0.1, "agent.command_retries": 0}
    values.update(overrides)
    config = load_config(None, values)
    link = FakeLink(flavour)
    link.set_fix(SwarmFrame.from_origin(config.swarm.origin), (0.0, 0.0, 0.0))
    log = AgentLog(logging.getLogger("test"), lambda: "agent 5")
    return take_control_for(link, config.agent, ALT, log), link


def run(control: TakeControl, link: FakeLink, position: np.ndarray = GROUND,
        until: Step = Step.DONE, t: float = T0, dt: float = 0.05,
        steps: int = 200) -> tuple[list[Step], float]:
    """Poll and advance until ``until``; the distinct steps seen, and the time reached."""
    seen: list[Step] = [control.step]
    for _ in range(steps):
        if control.step is until:
            return seen, t
        link.poll()
        t += dt
        step = control.advance(t, position)
        if step is not seen[-1]:
            seen.append(step)
    raise AssertionError(f"stuck at {control.step} (seen {seen})")


def test_the_flavour_picks_the_sequence() -> None:
    assert isinstance(setup(modes.ARDUPILOT)[0], ArduPilotTakeControl)
    assert isinstance(setup(modes.PX4)[0], Px4TakeControl)
    with pytest.raises(TakeControlError, match="neither ArduPilot"):
        setup("unknown")


def test_both_request_the_telemetry_streams() -> None:
    for flavour in (modes.ARDUPILOT, modes.PX4):
        _, link = setup(flavour)
        asked = {int(p.params[0]) for p in link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)}
        assert mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in asked


def test_px4_turns_off_the_onboard_streams_the_agent_does_not_read() -> None:
    _, link = setup(modes.PX4)
    intervals = {int(p.params[0]): p.params[1]
                 for p in link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)}
    for message_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
        assert intervals[message_id] == -1.0  # MAV_CMD_SET_MESSAGE_INTERVAL: -1 = off
    assert intervals[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] > 0.0


def _intervals(link: FakeLink, after: int = 0) -> dict[int, float]:
    """Message id -> the last SET_MESSAGE_INTERVAL interval (us) asked for it, among the
    interval requests after the first ``after``."""
    return {int(p.params[0]): p.params[1]
            for p in link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)[after:]}


SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
GPS_RAW_INT = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT
EKF_STATUS = mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT
EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE


@pytest.mark.parametrize("flavour,readiness", [
    # ArduPilot: back to the link's SRx_ group rates (interval 0); PX4: off (interval -1),
    # its onboard defaults being faster than the take-off's 1 Hz
    (modes.ARDUPILOT, {SYS_STATUS: 0.0, GPS_RAW_INT: 0.0, EKF_STATUS: 0.0}),
    (modes.PX4, {SYS_STATUS: -1.0, GPS_RAW_INT: -1.0}),
])
def test_in_the_air_the_streams_drop_to_what_the_agent_reads(flavour: str,
                                                             readiness: dict[int, float]) -> None:
    control, link = setup(flavour)
    taking_off = _intervals(link)
    assert taking_off[EXTENDED_SYS_STATE] == pytest.approx(2e5)  # 5 Hz: take-off, landed
    assert all(taking_off[m] == pytest.approx(1e6) for m in readiness)  # 1 Hz, for arming
    before = len(link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL))
    _, t = run(control, link, until=Step.CLIMB)
    assert _intervals(link, before) == {}  # nothing changes before the climb ends
    run(control, link, AT_ALTITUDE, t=t)
    assert control.done
    assert _intervals(link, before) == {EXTENDED_SYS_STATE: pytest.approx(1e6), **readiness}


def test_a_vehicle_taken_over_in_the_air_gets_the_in_flight_streams() -> None:
    control, link = setup(modes.ARDUPILOT)
    before = len(link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL))
    link.fly(SwarmFrame.from_origin((0.0, 0.0, 0.0)), (0.0, 0.0, ALT), "LOITER")
    run(control, link, AT_ALTITUDE)
    assert control.airborne_start
    assert _intervals(link, before)[EXTENDED_SYS_STATE] == pytest.approx(1e6)


def test_ardupilot_guid_options_guided_arm_takeoff_climb() -> None:
    control, link = setup(modes.ARDUPILOT)
    seen, t = run(control, link, until=Step.CLIMB)
    assert seen == [Step.FIX, Step.GUID_OPTIONS, Step.MODE, Step.ARM, Step.TAKEOFF, Step.CLIMB]
    assert link.params["GUID_OPTIONS"] == 48.0  # bits 4+5 set through the parameter protocol
    assert link.modes_asked() == ["GUIDED"] and link.armed and control.in_control
    (takeoff,) = link.sent(TAKEOFF)
    assert takeoff.params[6] == pytest.approx(ALT)  # param7: metres above home
    assert not control.streaming  # no setpoint before the vehicle is at altitude
    assert run(control, link, AT_ALTITUDE, t=t)[0][-1] is Step.DONE
    assert control.streaming and control.done


@pytest.mark.parametrize("policy,value,expected,read", [
    ("check", 0.0, 0.0, True),  # warned about, left alone
    ("set", 48.0, 48.0, True),  # already set
    ("ignore", 0.0, 0.0, False),  # not even read
])
def test_guid_options_policies(policy: str, value: float, expected: float, read: bool) -> None:
    control, link = setup(modes.ARDUPILOT, **{"agent.guid_options": policy})
    link.params["GUID_OPTIONS"] = value
    run(control, link, until=Step.MODE)
    params = [p for p in link.requests if hasattr(p, "set_value")]
    assert link.params["GUID_OPTIONS"] == expected
    assert bool(params) == read and all(p.set_value is None for p in params)


def test_px4_streams_first_then_offboard_arm_and_climbs_on_setpoints() -> None:
    control, link = setup(modes.PX4)
    seen, t = run(control, link, until=Step.PRESTREAM)
    assert control.streaming and link.modes_asked() == []
    start = t
    seen, t = run(control, link, until=Step.CLIMB, t=t)
    assert seen == [Step.PRESTREAM, Step.MODE, Step.ARM, Step.CLIMB]
    assert t - start >= 1.5  # agent.offboard_prestream of setpoints before OFFBOARD
    assert link.modes_asked() == ["OFFBOARD"] and link.armed
    assert link.sent(TAKEOFF) == []  # the climb is the agent's own setpoints
    assert control.streaming and control.climbing
    run(control, link, AT_ALTITUDE, t=t)
    assert control.done


@pytest.mark.parametrize("flavour,mode", [(modes.ARDUPILOT, "GUIDED"), (modes.PX4, "OFFBOARD")])
def test_a_vehicle_already_flying_is_taken_over_in_the_air(flavour: str, mode: str) -> None:
    control, link = setup(flavour)
    link.fly(SwarmFrame.from_origin((0.0, 0.0, 0.0)), (0.0, 0.0, ALT), "LOITER")
    seen, _ = run(control, link, AT_ALTITUDE)
    assert Step.TAKEOFF not in seen and Step.CLIMB not in seen
    assert control.airborne_start and link.modes_asked() == [mode]
    assert link.sent(ARM) == []


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
@pytest.mark.parametrize("command,step", [(MODE, Step.MODE), (ARM, Step.ARM)])
def test_a_denied_command_raises_command_rejected(flavour: str, command: int,
                                                  step: Step) -> None:
    control, link = setup(flavour)
    link.refuse(command, mavlink.MAV_RESULT_DENIED)
    with pytest.raises(CommandRejected) as refused:
        run(control, link)
    assert refused.value.command == command and refused.value.result == 2
    assert control.step is step


def test_a_refused_takeoff_raises_command_rejected() -> None:
    control, link = setup(modes.ARDUPILOT)
    link.refuse(TAKEOFF, mavlink.MAV_RESULT_UNSUPPORTED)
    with pytest.raises(CommandRejected, match="MAV_CMD_NAV_TAKEOFF refused"):
        run(control, link)


def test_an_unanswered_mode_raises_command_timeout() -> None:
    control, link = setup(modes.PX4)
    link.answer = lambda pending: None if pending.command == MODE else 0
    run(control, link, until=Step.MODE)
    control.advance(T0 + 100.0, GROUND)  # sends DO_SET_MODE
    link.expire()
    with pytest.raises(CommandTimeout):
        control.advance(T0 + 100.1, GROUND)


def test_a_mode_accepted_but_never_shown_raises() -> None:
    control, link = setup(modes.ARDUPILOT)
    link.mode_sticks = True  # DO_SET_MODE accepted, yet the heartbeat keeps the old mode
    with pytest.raises(TakeControlError,
                       match=r"GUIDED accepted but the heartbeat still shows STABILIZE \(1 "):
        run(control, link)


def test_no_fix_raises_after_connect_timeout() -> None:
    control, _ = setup(modes.ARDUPILOT, **{"agent.connect_timeout": 2.0})
    control.advance(T0, None)
    assert control.step is Step.FIX
    with pytest.raises(TakeControlError, match="no valid GLOBAL_POSITION_INT"):
        control.advance(T0 + 3.0, None)


def test_a_climb_that_never_arrives_raises() -> None:
    control, link = setup(modes.PX4, **{"agent.takeoff_timeout": 5.0})
    _, t = run(control, link, until=Step.CLIMB)
    control.advance(t, np.array([0.0, 0.0, 2.0]))
    with pytest.raises(TakeControlError, match=r"take-off: 2\.0 m after 5 s"):
        control.advance(t + 6.0, np.array([0.0, 0.0, 2.0]))


def test_a_temporarily_rejected_arm_is_retried() -> None:
    control, link = setup(modes.ARDUPILOT)
    link.refuse(ARM, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, times=3)
    run(control, link, until=Step.TAKEOFF)
    assert len(link.sent(ARM)) == 4 and link.armed


# ---------------------------------------------------------------- arming like a GCS
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


def prearm(link: FakeLink, ok: bool) -> None:
    link.health.sensors_enabled = PREARM
    link.health.sensors_health = PREARM if ok else 0


def test_arming_waits_until_the_autopilot_reports_ready() -> None:
    control, link = setup(modes.ARDUPILOT)
    prearm(link, ok=False)
    link.statustext.append("PreArm: Need Position Estimate")
    _, t = run(control, link, until=Step.ARM)
    for k in range(100):  # 5 s of not ready
        link.poll()
        control.advance(t + 0.05 * k, GROUND)
    assert link.sent(ARM) == [] and control.step is Step.ARM
    assert control.reason == "PreArm: Need Position Estimate"
    prearm(link, ok=True)
    run(control, link, until=Step.TAKEOFF, t=t + 5.0)
    assert len(link.sent(ARM)) == 1 and link.armed


def test_refused_arming_is_retried_every_two_seconds_until_it_succeeds() -> None:
    control, link = setup(modes.ARDUPILOT)
    texts = ["Arm: Gyros inconsistent", "Arm: AHRS: waiting for home",
             "Arm: Need Position Estimate"]
    for text in texts:
        link.refuse(ARM, mavlink.MAV_RESULT_FAILED, text=text)
    _, t = run(control, link, until=Step.ARM)
    reasons = set()
    start = t
    while control.step is Step.ARM:
        link.poll()
        t += 0.05
        control.advance(t, GROUND)
        reasons.add(control.reason)
        assert t - start < 60.0
    attempts = link.sent(ARM)
    assert len(attempts) == len(texts) + 1 and link.armed  # success after 3 refusals
    assert control.arm_attempts == len(attempts)
    assert (t - start) >= 3 * 2.0 - 0.1  # never more often than every ARM_INTERVAL
    assert set(texts) <= reasons


def test_arming_gives_up_after_arm_timeout_with_the_latest_reason() -> None:
    control, link = setup(modes.PX4, **{"agent.arm_timeout": 10.0})
    link.refuse(ARM, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, times=100,
                text="Arming denied: Resolve system health failures first")
    _, t = run(control, link, until=Step.ARM)
    with pytest.raises(CommandRejected) as refused:
        run(control, link, t=t, steps=1000)
    message = str(refused.value)
    assert "MAV_CMD_COMPONENT_ARM_DISARM refused" in message
    assert "Arming denied: Resolve system health failures first" in message
    assert 3 <= len(link.sent(ARM)) <= 10 / 2.0 + 1  # every 2 s over 10 s, not 23 a second
    assert f"{len(link.sent(ARM))} attempts in 10 s" in message


def test_a_vehicle_never_ready_fails_with_what_it_reports() -> None:
    control, link = setup(modes.ARDUPILOT, **{"agent.arm_timeout": 5.0})
    link.health.gps_fix_type = 1
    _, t = run(control, link, until=Step.ARM)
    with pytest.raises(TakeControlError, match="not ready to arm within 5 s: GPS fix type 1"):
        run(control, link, t=t, steps=1000)
    assert link.sent(ARM) == []


@pytest.mark.parametrize("flags,ready", [
    (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_PRED_POS_HORIZ_ABS, True),
    (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_POS_HORIZ_ABS, True),
    (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ, False),  # no position estimate
    (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_POS_HORIZ_ABS
     | mavlink.EKF_CONST_POS_MODE, False),
])
def test_ekf_flags_decide_readiness(flags: int, ready: bool) -> None:
    from swarm_bridge.agent.readiness import not_ready
    from swarm_bridge.link.health import VehicleHealth

    assert (not_ready(VehicleHealth(ekf_flags=flags)) == []) is ready
    assert not_ready(VehicleHealth()) == []  # nothing heard: nothing blocks


def test_a_refused_stream_request_does_not_stop_taking_control(caplog: Any) -> None:
    control, link = setup(modes.ARDUPILOT)
    for pending in link.sent(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL):
        if int(pending.params[0]) == mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            pending.done, pending.error = True, CommandRejected(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_FAILED, 5)
    with caplog.at_level(logging.WARNING):
        run(control, link, AT_ALTITUDE)
    assert control.done and "no EKF_STATUS_REPORT stream" in caplog.text


# ---------------------------------------------------------------- a lossy link
def test_an_arm_whose_ack_was_lost_is_tried_again() -> None:
    control, link = setup(modes.ARDUPILOT)
    link.answer = lambda pending: None if pending.command == ARM else 0
    _, t = run(control, link, until=Step.ARM)
    control.advance(t, GROUND)  # sends the arm
    link.expire()  # every attempt unanswered: the command or its ack lost
    link.answer = None
    run(control, link, until=Step.TAKEOFF, t=t)
    assert len(link.sent(ARM)) == 2 and link.armed


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_a_mode_accepted_but_not_shown_is_asked_again(flavour: str, caplog: Any) -> None:
    # the heartbeats that showed it were lost, or the autopilot left the mode again
    control, link = setup(flavour, **{"agent.command_retries": 2})
    _, t = run(control, link, until=Step.MODE)
    link.mode_sticks = True
    with caplog.at_level(logging.WARNING):
        for _ in range(100):  # 5 s: the heartbeat timeout (3 s) after the first ack
            link.poll()
            t += 0.05
            control.advance(t, GROUND)
        assert len(link.sent(MODE)) == 2 and control.step is Step.MODE
        link.mode_sticks = False
        run(control, link, until=Step.ARM, t=t)
    assert control.mode_attempts == 3 and link.in_control_mode
    assert caplog.text.count("accepted but the heartbeat still shows") == 2


def test_a_takeoff_refused_while_the_vehicle_climbs_goes_on() -> None:
    # the first attempt went through, its ack was lost; the retry finds it flying
    control, link = setup(modes.ARDUPILOT)
    link.refuse(TAKEOFF, mavlink.MAV_RESULT_FAILED, text="Takeoff: already flying")
    _, t = run(control, link, until=Step.TAKEOFF)
    control.advance(t, GROUND)
    link.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
    seen, _ = run(control, link, until=Step.CLIMB, t=t)
    assert seen[-1] is Step.CLIMB


@pytest.mark.parametrize("flavour", [modes.ARDUPILOT, modes.PX4])
def test_the_climb_ends_only_once_the_vertical_speed_has_settled(flavour: str) -> None:
    control, link = setup(flavour)
    _, t = run(control, link, until=Step.CLIMB)
    climbing = np.array([0.0, 0.0, 2.4])  # m/s ENU: at the altitude but still going up
    for k in range(20):
        assert control.advance(t + 0.05 * k, AT_ALTITUDE, climbing) is Step.CLIMB
    assert control.advance(t + 1.0, AT_ALTITUDE, np.array([0.5, 0.0, 0.1])) is Step.DONE
