"""The ``[agent]`` section: the live flock agent's control loop, link timing, take-off and
exit behaviour."""

from __future__ import annotations

from typing import Annotated

from swarm_bridge.section import FLOAT_MAX, Section, check, non_negative, one_of, positive

Positive = Annotated[float, positive()]
Start = one_of("command", "immediately")
ExitAction = one_of("hold", "land")
OnReboot = one_of("leave", "retake")
GuidOptions = one_of("set", "check", "ignore")


class AgentConfig(Section):
    """One vehicle's agent (see :mod:`swarm_bridge.agent.agent`)."""

    rate: Annotated[float, check("a rate 1 Hz <= rate <= 200 Hz", ge=1.0, le=200.0)] \
        = 20.0  # Hz: control loop rate
    max_age: Positive = 1.0  # s: neighbour states and own fixes older than this are stale
    # s: while a neighbour state is older than this, a flocking agent brakes to a hover
    neighbour_timeout: Positive = 1.0
    # control periods: a tick later than this (a starved agent) brakes to a hover through
    # the autopilot's velocity loop instead of sending an acceleration (so does an own fix
    # older than max_age)
    max_lateness: Annotated[float, check("a number of periods >= 1", ge=1.0,
                                         le=FLOAT_MAX)] = 4.0
    # m: a vehicle farther than this from swarm.origin (ground distance) stops the agent
    max_origin_distance: Positive = 10_000.0
    # s: neighbour positions advanced by v * min(age, this)
    max_extrapolation: Annotated[float, non_negative("a finite time >= 0 s")] = 0.5
    # widen the safety filter's pairwise barriers by what the neighbour states' and the
    # own fix's ages leave unknown (swarm_bridge/flock/stale.py): for states delayed on
    # the way (a radio mesh); off by default, since in a CPU-starved swarm the wide
    # margins made the filter push hard and the late agents held those pushes (README,
    # "Safety under overload"), where the old-neighbour brake below does better
    age_margin: bool = False
    # m: a live neighbour nearer than this whose state is older than old_neighbour_age,
    # while another neighbour's is younger, brakes an agent in the air through the
    # autopilot's velocity loop (all of them old: the neighbour_timeout brake); 0: off
    old_neighbour_range: Annotated[float, non_negative("a distance >= 0 m (0: off)")] = 30.0
    # s: ... the age (the law and its filter leave out states older than max_age or
    # neighbour_timeout, and with age_margin keep a margin for younger ones)
    old_neighbour_age: Positive = 1.0
    # 1/s: a spaced agent navigating by agreed centroid estimates (spaced.consensus_rate)
    # pulls its estimate toward its own (the centroid of the agents in its sight) at this
    # rate, so that what asynchronous mixing moved the agreed point by (staggered starts,
    # missed ticks: docs/flock-benchmark.md, "The live agent") fades out; 0: off
    consensus_leak: Annotated[float, non_negative("a rate >= 0 1/s (0: off)")] = 0.05
    # flock on the swarm command start (command) or once airborne (immediately)
    start: Start = "command"
    exit_action: ExitAction = "hold"  # on exit leave the vehicle holding or land
    # the vehicle rebooted: stop and leave the swarm (leave) or take off again (retake)
    on_reboot: OnReboot = "leave"
    # ArduPilot GUID_OPTIONS bits 4+5 (raw accel): set, check or ignore
    guid_options: GuidOptions = "set"
    # Hz: GLOBAL_POSITION_INT stream rate requested (the control tick reads one fix;
    # keep it at least agent.rate)
    stream_rate: Annotated[float, check("a rate >= 20 Hz", ge=20.0, le=FLOAT_MAX)] = 20.0
    connect_timeout: Positive = 30.0  # s: wait for the autopilot's first heartbeat
    heartbeat_timeout: Positive = 3.0  # s: autopilot heartbeat silence = link lost
    command_timeout: Positive = 1.0  # s: wait for each COMMAND_ACK / PARAM_VALUE
    # retries of a command or parameter request
    command_retries: Annotated[int, check("an integer >= 0", ge=0)] = 3
    arm_timeout: Positive = 120.0  # s: keep trying to arm (every ~2 s, once ready) this long
    # m above the origin (ENU up): this vehicle's take-off altitude, where it waits for
    # start; 0 means swarm.altitude (sitl gives each vehicle of a 3-D flock its own)
    altitude: Annotated[float, non_negative("an altitude >= 0 m (0: swarm.altitude)")] = 0.0
    takeoff_timeout: Positive = 60.0  # s: from arming to reaching the flight altitude
    takeoff_tolerance: Positive = 0.5  # m: airborne once within this of the altitude
    # m/s: ... and once the climb has settled: vertical speed below this
    takeoff_settle_speed: Positive = 0.3
    # s: PX4: setpoints streamed before OFFBOARD
    offboard_prestream: Annotated[float, check("a time > 1 s (PX4 rule)", gt=1.0,
                                               le=FLOAT_MAX)] = 1.5
    alt_kp: Positive = 1.0  # 1/s^2: altitude hold P gain
    alt_kd: Positive = 2.0  # 1/s: altitude hold D gain
    alt_max_accel: Positive = 3.0  # m/s^2: altitude hold vertical acceleration limit
    # vehicle sysid to fly (0 = the first autopilot heard)
    sysid: Annotated[int, check("a MAVLink sysid 1..255 (0 = any)", ge=0, le=255)] = 0
