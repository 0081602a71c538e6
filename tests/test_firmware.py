"""The agent flying the real firmware: ArduCopter SITL and PX4 SIH (``shared/`` builds, or
``SWARM_BRIDGE_ARDUCOPTER`` / ``SWARM_BRIDGE_PX4``); skipped where a binary is absent.

One boot of three vehicles per firmware is shared by the checks of that firmware (a
module-scoped flight): agents started while the firmware boots take off; the three
flock to d; in the air the readiness streams stop; a mode change gives the pilot
control (vehicle 1); a killed agent's vehicle stops after GUID_TIMEOUT / leaves OFFBOARD
after COM_OF_LOSS_T, and then an acceleration step flies (vehicle 2); SIGINT to
``swarm-bridge agent`` leaves BRAKE / HOLD (vehicle 3). The agents run with the default
``connect_timeout`` and ``arm_timeout``: they wait for the autopilot to be ready and try
to arm at most every ``ARM_INTERVAL``.
Vehicles 1 and 2 are flown by agents in this process, vehicle 3 by a ``swarm-bridge
agent`` process sharing their Zenoh session.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from agent_support import agent_config, drive, free_tcp_port
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from share_util import subprocess_env, swarm_bridge_cmd

from swarm_bridge.agent.agent import Agent
from swarm_bridge.agent.host import shutdown_agents
from swarm_bridge.agent.phases import AgentPhase
from swarm_bridge.agent.take_control import ARM_INTERVAL
from swarm_bridge.config import ZenohConfig
from swarm_bridge.frames import NED_TO_ENU, SwarmFrame
from swarm_bridge.link import MavlinkLink
from swarm_bridge.link.setpoint_form import SetpointForm, setpoint_form_for
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session
from swarm_bridge.sitl.firmware import (
    ARDUCOPTER,
    PX4,
    FirmwareFleet,
    FirmwareMissingError,
    Home,
    firmware_binary,
    missing_reason,
    start_firmware,
)

pytestmark = [pytest.mark.firmware, pytest.mark.protocol]

ORIGIN = (47.397742, 8.545594, 488.0)
EAST = (0.0, 25.0, 50.0)  # m, the vehicles' homes along the swarm frame's east axis
ALT = 10.0  # m
HOLD_MODE = {ARDUCOPTER: "BRAKE", PX4: "HOLD"}
PILOT_MODE = {ARDUCOPTER: "LOITER", PX4: "HOLD"}
CONTROL_MODE = {ARDUCOPTER: "GUIDED", PX4: "OFFBOARD"}


def _skip_without(kind: str) -> None:
    reason = missing_reason(kind)
    if reason is not None:
        pytest.skip(reason)


@dataclass
class Flight:
    """One firmware boot: three vehicles, two in-process agents, one agent process."""

    kind: str
    fleet: FirmwareFleet
    bus: SwarmBus
    agents: list[Agent]
    child: subprocess.Popen[str]
    stderr_path: Path
    airborne: str | None = None  # why the take-off failed, None once all three are READY
    notes: dict[str, float] = field(default_factory=dict)
    reasons: set[str] = field(default_factory=set)
    """The autopilots' not-ready reasons the in-process agents showed while taking control."""

    @property
    def frame(self) -> SwarmFrame:
        return SwarmFrame.from_origin(ORIGIN)

    def step(self, seconds: float) -> None:
        drive(self.agents, _after(seconds), seconds + 5.0)

    def observe(self, index: int) -> MavlinkLink:
        """A second MAVLink session with vehicle ``index`` (a ground station's)."""
        vehicle = self.fleet.vehicles[index]
        link = MavlinkLink(vehicle.observer, sysid=vehicle.sysid, command_timeout=1.0)
        link.wait_heartbeat(20.0)  # its own heartbeat tells PX4 where to answer
        link.request_interval(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20.0)
        return link


def _after(seconds: float) -> Callable[[], bool]:
    end = time.monotonic() + seconds
    return lambda: time.monotonic() >= end


def _write_config(path: Path) -> Path:
    path.write_text("\n".join([
        "[swarm]", f"origin = [{ORIGIN[0]}, {ORIGIN[1]}, {ORIGIN[2]}]", f"altitude = {ALT}",
        "", "[agent]", "start = \"command\"", "takeoff_timeout = 120.0", ""]))
    return path


@pytest.fixture(scope="module", params=[ARDUCOPTER, PX4])
def flight(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
           ) -> Iterator[Flight]:
    """Boot three vehicles of one firmware and start the agents at once (during boot)."""
    kind = request.param
    _skip_without(kind)
    folder = tmp_path_factory.mktemp(f"firmware-{kind}")
    frame = SwarmFrame.from_origin(ORIGIN)
    homes = [Home(*frame.to_geodetic(np.array([east, 0.0, 0.0]))) for east in EAST]
    fleet = start_firmware(kind, homes, folder)
    try:
        yield from _fly_flight(kind, fleet, folder)
    finally:
        fleet.stop()


def _fly_flight(kind: str, fleet: FirmwareFleet, folder: Path) -> Iterator[Flight]:
    port = free_tcp_port()
    session = open_session(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    bus = SwarmBus(session, f"firmware-{kind}")
    config = agent_config(**{"swarm.origin": list(ORIGIN), "swarm.altitude": ALT,
                             "agent.takeoff_timeout": 120.0})
    agents = [Agent.connect(config, connection, bus) for connection in fleet.connections[:2]]
    stderr_path = folder / "agent3.log"
    with open(stderr_path, "w") as stderr:
        child = subprocess.Popen(
            swarm_bridge_cmd("agent", "--config", str(_write_config(folder / "agent.toml")),
                             "--mavlink", fleet.connections[2], "--swarm", bus.swarm,
                             "--zenoh-connect", f"tcp/127.0.0.1:{port}", "--status", "5"),
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=stderr, text=True)
    state = Flight(kind, fleet, bus, agents, child, stderr_path)
    try:
        def all_ready() -> bool:
            state.reasons.update(a.control.reason for a in agents
                                 if a.control is not None and a.control.reason)
            third = bus.latest().get(fleet.vehicles[2].sysid)
            return (all(a.phase is AgentPhase.READY for a in agents) and third is not None
                    and third.record.position[2] > ALT - 1.0)

        try:
            state.notes["takeoff_s"] = drive(agents, all_ready, 180.0, "all three airborne")
        except AssertionError as exc:
            state.airborne = f"{exc}; agent 3: {stderr_path.read_text()[-1500:]}"
        yield state
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(10)
        shutdown_agents(agents)
        bus.close()
        session.close()


def _airborne(flight: Flight) -> None:
    if flight.airborne is not None:
        pytest.fail(f"the flight never got airborne: {flight.airborne}")


def test_agents_started_during_boot_take_off(flight: Flight) -> None:
    _airborne(flight)
    print(f"{flight.kind}: three agents started at boot airborne after "
          f"{flight.notes['takeoff_s']:.0f} s")
    print(f"{flight.kind}: reasons shown while not ready: {sorted(flight.reasons)}")
    took = flight.notes["takeoff_s"]
    for agent in flight.agents:
        assert agent.link.in_control_mode and agent.link.armed
        assert abs(agent.position[2] - ALT) < 1.5
        attempts = agent.control.arm_attempts if agent.control else 0
        assert 1 <= attempts <= took / ARM_INTERVAL + 1  # at most every ARM_INTERVAL


def test_three_agents_flock_to_d(flight: Flight) -> None:
    _airborne(flight)
    flight.bus.send_command("start", repeats=3)
    drive(flight.agents, lambda: all(a.phase is AgentPhase.FLOCKING for a in flight.agents),
          10.0, "flocking")
    flight.step(45.0)
    gaps = []
    for _ in range(10):  # the spacing over the last 5 s, not one instant
        flight.step(0.5)
        third = flight.bus.latest()[flight.fleet.vehicles[2].sysid].record.position
        points = np.array([a.position[:2] for a in flight.agents] + [third[:2]])
        pairs = [np.linalg.norm(points[i] - points[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
        gaps.append(sorted(pairs)[:2])  # a line: the two neighbour distances
    gaps = np.array(gaps)
    d = flight.agents[0].config.flock.d
    print(f"{flight.kind}: gaps over the last 5 s: mean {gaps.mean(axis=0).round(2)} m, "
          f"spread {np.ptp(gaps, axis=0).round(2)} m (d = {d:g} m)")
    assert np.all(np.abs(gaps.mean(axis=0) - d) < 2.5)
    for agent in flight.agents:
        assert abs(agent.position[2] - ALT) < 1.5
        assert agent.stats.setpoints_skipped == 0


def test_in_the_air_the_readiness_streams_stop(flight: Flight) -> None:
    """Once in control in the air the agents asked for EXTENDED_SYS_STATE at 1 Hz (5 Hz
    for the take-off) and for no readiness messages: ArduCopter's default (interval 0) is
    its SR0_ group rates, 0; PX4's are off (interval -1)."""
    _airborne(flight)
    readiness = ["SYS_STATUS", "GPS_RAW_INT"] + (["EKF_STATUS_REPORT"]
                                                 if flight.kind == ARDUCOPTER else [])
    before = [dict(a.link.stats.counts) for a in flight.agents]
    seconds = 8.0
    flight.step(seconds)
    for agent, held in zip(flight.agents, before, strict=True):
        got = {kind: agent.link.stats.counts.get(kind, 0) - held.get(kind, 0)
               for kind in ["GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE", *readiness]}
        print(f"{flight.kind}: agent {agent.sysid} received in {seconds:g} s: {got}")
        assert got["GLOBAL_POSITION_INT"] > 10 * seconds  # the fixes still come
        assert 0 < got["EXTENDED_SYS_STATE"] <= 2 * seconds
        assert all(got[kind] <= 1 for kind in readiness)


def test_mode_change_gives_the_pilot_control(flight: Flight) -> None:
    _airborne(flight)
    agent = flight.agents[0]
    gcs = flight.observe(0)
    try:
        gcs.wait(gcs.set_mode(PILOT_MODE[flight.kind]), 10.0)
        drive(flight.agents, lambda: agent.phase is AgentPhase.PILOT, 10.0, "pilot phase")
        sent = agent.link.stats.sent_setpoints
        flight.step(2.0)
        assert agent.link.stats.sent_setpoints == sent
        assert agent.link.mode == PILOT_MODE[flight.kind] and agent.link.armed
    finally:
        gcs.close()


def test_killed_agent_vehicle_stops_then_an_acceleration_step_flies(flight: Flight) -> None:
    """The agent of vehicle 2 stops stepping (what a kill looks like to the vehicle):
    ArduCopter stops after GUID_TIMEOUT and stays in GUIDED; PX4 leaves OFFBOARD after
    COM_OF_LOSS_T. Then, back at ALT, 1 m/s^2 north for 3 s from hover, in the agent's
    setpoint form, flies the vehicle north at more than half the ideal 3 m/s (PX4's
    open-loop response to an acceleration-only setpoint stays near 1 m/s).

    PX4 SIH has no RC (COM_RC_IN_MODE 1, manual control lost), so the Position mode its
    offboard-loss failsafe picks (COM_OBL_RC_ACT 0) flies PX4's descend set-point: level,
    MPC_LAND_SPEED (0.7 m/s) down, no horizontal hold. A vehicle left in it for about 14 s
    lands, and a step from the ground does not fly; so the vehicle is taken back into
    OFFBOARD as soon as it has left it, and climbs back to ALT before the step."""
    _airborne(flight)
    killed = flight.agents.pop(1)
    lost = time.monotonic()
    gcs = flight.observe(1)
    try:
        flight.step(5.0)  # longer than GUID_TIMEOUT (3 s) and COM_OF_LOSS_T (1 s)

        def stopped() -> bool:
            gcs.poll()
            if flight.kind == PX4:  # out of OFFBOARD (descending, not braking)
                return gcs.mode != "" and not gcs.in_control_mode
            fix = gcs.fix
            slow = fix is not None and np.linalg.norm(fix.velocity_ned[:2]) < 0.3
            return slow and gcs.in_control_mode

        drive(flight.agents, stopped, 30.0, f"{flight.kind} vehicle stopped")
        print(f"{flight.kind}: the killed agent's vehicle, {killed.position[2]:.1f} m up at the "
              f"kill, stopped in {gcs.mode} {time.monotonic() - lost:.1f} s after it, at "
              f"{_altitude(flight, gcs):.1f} m")
        assert gcs.armed
        form = setpoint_form_for(gcs.flavour, flight.frame)
        hold = _hold_at(ALT)
        if flight.kind == PX4:  # back into OFFBOARD: setpoints first, then the mode, the
            # setpoints going on while the request awaits its ack (without them for
            # COM_OF_LOSS_T, PX4 would leave OFFBOARD again at once)
            _fly(flight, gcs, form, hold, 1.5)
            request = gcs.set_mode("OFFBOARD")
            _fly(flight, gcs, form, hold, 10.0, until=lambda: request.done)
            request.check()
        _fly(flight, gcs, form, hold, 30.0, until=lambda: _hovering_at(flight, gcs, ALT))
        _fly(flight, gcs, form, hold, 2.0)
        assert gcs.in_control_mode, f"{flight.kind} in {gcs.mode} before the step"
        up = _altitude(flight, gcs)
        start = f"from {up:.1f} m up, landed state {gcs.landed_state}"
        assert abs(up - ALT) < 1.5, f"{flight.kind} not back at {ALT} m: {start}"
        gaps: list[float] = []
        velocity = _fly(flight, gcs, form, lambda p, v: np.array([0.0, 1.0, -v[2]]), 3.0,
                        gaps=gaps)
        print(f"{flight.kind}: after 1 m/s^2 north for 3 s from hover: v_north "
              f"{velocity[1]:.2f} m/s (ideal 3.0); {len(gaps)} setpoints, longest gap "
              f"{max(gaps, default=0.0):.2f} s, in {gcs.mode}, {start}")
        assert velocity[1] > 1.5, (f"{len(gaps)} setpoints, longest gap "
                                   f"{max(gaps, default=0.0):.2f} s, mode {gcs.mode}, {start}")
    finally:
        gcs.close()
        killed.link.close()


Command = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""ENU m/s^2 from the ENU position (m) and velocity (m/s)."""


def _hold_at(altitude: float) -> Command:
    """Brake horizontally and settle at ``altitude`` (m, ENU up): a damped second order
    of about 1.4 s^-1 (1.5 m/s^2 at most)."""
    def command(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        up = 2.0 * (altitude - position[2]) - 2.0 * velocity[2]
        return np.array([-velocity[0], -velocity[1], float(np.clip(up, -1.5, 1.5))])
    return command


def _altitude(flight: Flight, gcs: MavlinkLink) -> float:
    """The vehicle's height (m, ENU up) by the observer's last fix (nan before any)."""
    fix = gcs.fix
    return math.nan if fix is None else float(flight.frame.to_enu(fix.lat, fix.lon, fix.alt)[2])


def _hovering_at(flight: Flight, gcs: MavlinkLink, altitude: float) -> bool:
    """Within 0.5 m of ``altitude`` and slower than 0.3 m/s, by the observer's last fix."""
    fix = gcs.fix
    return (fix is not None and abs(_altitude(flight, gcs) - altitude) < 0.5
            and float(np.linalg.norm(fix.velocity_ned)) < 0.3)


def _fly(flight: Flight, gcs: MavlinkLink, form: SetpointForm, command: Command,
         seconds: float, until: Callable[[], bool] = lambda: False,
         gaps: list[float] | None = None) -> np.ndarray:
    """Send ``command(position, velocity)`` (ENU m/s^2 from ENU m and m/s) through ``form``
    at 20 Hz for ``seconds`` (or until ``until()``) while the agents go on; return the last
    ENU velocity (m/s). ``gaps`` gets the s since the previous setpoint of each one sent."""
    end = time.monotonic() + seconds
    velocity = np.zeros(3)
    sent = time.monotonic()
    while time.monotonic() < end and not until():
        gcs.poll()
        for agent in flight.agents:
            agent.step()
        fix = gcs.fix
        if fix is not None:
            position = flight.frame.to_enu(fix.lat, fix.lon, fix.alt)
            velocity = NED_TO_ENU @ fix.velocity_ned
            now = time.monotonic()
            form.send(gcs, command(position, velocity), position, velocity, now)
            if gaps is not None:
                gaps.append(now - sent)
            sent = now
        time.sleep(0.05)
    return velocity


def test_sigint_leaves_the_vehicle_in_hold(flight: Flight) -> None:
    _airborne(flight)
    flight.child.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 20.0
    while flight.child.poll() is None and time.monotonic() < deadline:
        flight.step(0.2)
    log = flight.stderr_path.read_text()
    assert flight.child.returncode == 0, log[-2000:]
    assert "vehicle left in" in log
    gcs = flight.observe(2)
    try:
        drive(flight.agents, lambda: gcs.poll() >= 0 and gcs.mode != "", 5.0, "a heartbeat")
        assert gcs.mode in (HOLD_MODE[flight.kind], "LOITER"), log[-2000:]
        assert gcs.armed
    finally:
        gcs.close()


def test_firmware_missing_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FirmwareMissingError, match="SWARM_BRIDGE_PX4"):
        firmware_binary(PX4, tmp_path / "nothing")
