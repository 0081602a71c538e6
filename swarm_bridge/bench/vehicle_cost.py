"""``bench fleet``'s **cost** measurement: vehicle-sim CPU per vehicle, independent of load.

``count`` vehicles run in this process on a simulated clock (100 physics steps and
service calls per simulated second, as the fleet's loop does when it keeps up), each
flying in GUIDED (ArduPilot) or OFFBOARD (PX4) with what a swarm agent gives it: a GCS
HEARTBEAT at 1 Hz, the agent's SET_MESSAGE_INTERVAL streams
(:data:`swarm_bridge.agent.take_control.STREAMS`, GLOBAL_POSITION_INT at the default
``agent.stream_rate``) and a setpoint per control tick (``agent.rate``) in the form the
agent sends that autopilot (:mod:`swarm_bridge.link.setpoint_form`): ArduPilot an
acceleration-only SET_POSITION_TARGET_LOCAL_NED with GUID_OPTIONS bits 4+5, PX4 a
SET_POSITION_TARGET_GLOBAL_INT with position, velocity and acceleration feed-forward; the
commanded acceleration (0.5 m/s^2) changes sign every second, so the vehicles stay near
their hover point. Every frame is really sent (``sendto`` on a UDP socket to a sink) and
written to a tlog per vehicle, as ``sitl`` does by default. Only the vehicles' work is
timed (process CPU time, so other processes' load does not count), stepped as the fleet
steps and services them (:class:`vehicle_sim.batch.SteadyFlight`,
:func:`vehicle_sim.fleet.service_due`): the inbound frames are packed before the window.
The figure is CPU seconds per vehicle per simulated second, i.e. the fraction of a core
one vehicle needs in real time.
"""

from __future__ import annotations

import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.agent.take_control import GUID_OPTIONS_RAW_ACCEL, STREAMS
from swarm_bridge.link.session import ACCEL_TYPE_MASK, POSITION_TARGET_TYPE_MASK
from vehicle_sim import FleetConfig, Vehicle
from vehicle_sim.batch import SteadyFlight
from vehicle_sim.fleet import TlogWriter, service_due

M = mavlink
GCS_SYSID, GCS_COMPID = 255, 190
PEER = ("127.0.0.1", 14550)  # the agent's address as the vehicles see it
STEP = 0.01  # s: the fleet's default physics step
KEY = bytes(range(32))  # the signing key of a signed run
TAKEOFF_ALT = 10.0  # m
PX4_OFFBOARD = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)  # PX4 main mode OFFBOARD
AP_GUIDED = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
SETPOINT_ACCEL = 0.5  # m/s^2 north and east, the sign flipped every second


class _Sink:
    """A transport whose ``sendto`` really sends, to a socket that nobody reads (once its
    buffer is full the kernel drops what arrives, as it does for a slow agent)."""

    def __init__(self) -> None:
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.bind(("127.0.0.1", 0))
        self.addr = self.rx.getsockname()
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def sendto(self, data: bytes, _addr: tuple[str, int]) -> None:
        self.tx.sendto(data, self.addr)

    def close(self) -> None:
        self.rx.close()
        self.tx.close()


class _Agents:
    """The agents' side: a pymavlink encoder (signing when ``signed``) per run."""

    def __init__(self, signed: bool) -> None:
        self.enc = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        if signed:
            self.enc.signing.secret_key = KEY
            self.enc.signing.sign_outgoing = True
            self.enc.signing.link_id = 1
            self.enc.signing.timestamp = int((time.time() - 1420070400) * 1e5)

    def pack(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.enc))

    def heartbeat(self) -> bytes:
        return self.pack(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                     0, 0, 0, 3))

    def command(self, sysid: int, cmd: int, *params: float) -> bytes:
        p = [*params, *([0.0] * (7 - len(params)))]
        return self.pack(M.MAVLink_command_long_message(sysid, 1, cmd, 0, *p))

    def setpoint(self, v: Vehicle, accel: float) -> bytes:
        """The agent's setpoint for ``v``'s autopilot commanding ``accel`` m/s^2 north and
        east: ArduPilot acceleration only (LOCAL_NED), PX4 the reference state at the hover
        point with the acceleration as feed-forward (GLOBAL_INT, AMSL)."""
        if v.px4:
            h = v.home
            return self.pack(M.MAVLink_set_position_target_global_int_message(
                0, v.sysid, 1, M.MAV_FRAME_GLOBAL_INT, POSITION_TARGET_TYPE_MASK,
                round(h.lat * 1e7), round(h.lon * 1e7), h.alt + TAKEOFF_ALT, 0, 0, 0,
                accel, accel, 0, 0, 0))
        return self.pack(M.MAVLink_set_position_target_local_ned_message(
            0, v.sysid, 1, M.MAV_FRAME_LOCAL_NED, ACCEL_TYPE_MASK, 0, 0, 0, 0, 0, 0,
            accel, accel, 0, 0, 0))


def bench_cost(count: int, flavour: str, seconds: float, signed: bool = False
               ) -> dict[str, Any]:
    """Time ``seconds`` of simulated flight of ``count`` vehicles; the figures."""
    agent = AgentConfig()
    clock = [1000.0]

    def now() -> float:
        return clock[0]

    cfg = FleetConfig(count=count, flavour=flavour)
    vehicles = [Vehicle(1 + k, flavour, cfg.vehicle_home(k), dt=STEP, clock=now,
                        signing_key=KEY if signed else None) for k in range(count)]
    for v in vehicles:
        v.set_param("SIM_BOOT_TIME", 0.0)  # the cost of flying, not of the boot's wait
        if not v.px4:
            v.set_param("GUID_OPTIONS", GUID_OPTIONS_RAW_ACCEL)  # as the agent sets it
    flight = SteadyFlight(vehicles, STEP)  # the fleet's stepping
    agents = _Agents(signed)
    sink = _Sink()
    tlog_dir = tempfile.TemporaryDirectory(prefix="vehicle-cost-")
    tlogs = [TlogWriter(Path(tlog_dir.name) / f"vehicle_{v.sysid}.tlog") for v in vehicles]
    per_second = round(1.0 / STEP)
    tick = max(1, round(1.0 / (agent.rate * STEP)))

    def run(steps: int, inbound: dict[int, list[tuple[Vehicle, bytes]]]) -> None:
        for i in range(steps):
            clock[0] += STEP
            flight.step()
            for v, frame in inbound.get(i, ()):
                v.on_datagram(frame, PEER)
            service_due(vehicles, clock[0])

    def flying(steps: int, setpoints: bool) -> dict[int, list[tuple[Vehicle, bytes]]]:
        inbound: dict[int, list[tuple[Vehicle, bytes]]] = {}
        for i in range(steps):
            if setpoints and i % tick == 0:
                accel = SETPOINT_ACCEL if (i // per_second) % 2 == 0 else -SETPOINT_ACCEL
                inbound[i] = [(v, agents.setpoint(v, accel)) for v in vehicles]
            if i % per_second == 0:
                inbound.setdefault(i, []).extend((v, agents.heartbeat()) for v in vehicles)
        return inbound

    try:
        for v, tlog in zip(vehicles, tlogs, strict=True):
            v.attach(sink, [], tlog)
            frames = [agents.heartbeat()]
            for message_id, rate in STREAMS:
                hz = agent.stream_rate if rate is None else rate
                frames.append(agents.command(v.sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                             message_id, 1e6 / hz))
            if flavour == "px4":
                frames.append(agents.command(v.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
                frames.append(agents.command(v.sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                             TAKEOFF_ALT))
            else:
                frames.append(agents.command(v.sysid, M.MAV_CMD_DO_SET_MODE, *AP_GUIDED))
                frames.append(agents.command(v.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
                frames.append(agents.command(v.sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                             TAKEOFF_ALT))
            for frame in frames:
                v.on_datagram(frame, PEER)
        climb = round(8.0 / STEP)
        run(climb, flying(climb, setpoints=False))
        prestream = round(2.0 / STEP)
        run(prestream, flying(prestream, setpoints=True))
        if flavour == "px4":
            for v in vehicles:
                v.on_datagram(agents.command(v.sysid, M.MAV_CMD_DO_SET_MODE, *PX4_OFFBOARD),
                              PEER)
        steps = round(seconds / STEP)
        inbound = flying(steps, setpoints=True)
        tx0 = sum(v.stats.tx_messages for v in vehicles)
        rx0 = sum(v.stats.rx_messages for v in vehicles)
        array0 = flight.array_steps
        cpu0 = time.process_time()
        run(steps, inbound)
        cpu = time.process_time() - cpu0
        in_arrays = (flight.array_steps - array0) / (steps * count)
        flight.release_all()
    finally:
        sink.close()
        for tlog in tlogs:
            tlog.close()
        tlog_dir.cleanup()
    simulated = steps * STEP
    return {
        "flavour": flavour, "vehicles": count, "signed": signed,
        "simulated_s": round(simulated, 2), "cpu_s": round(cpu, 3),
        "cpu_ms_per_vehicle_s": round(cpu / simulated / count * 1000.0, 3),
        "tx_msgs_per_vehicle_s": round((sum(v.stats.tx_messages for v in vehicles) - tx0)
                                       / simulated / count, 1),
        "rx_msgs_per_vehicle_s": round((sum(v.stats.rx_messages for v in vehicles) - rx0)
                                       / simulated / count, 1),
        "in_arrays": round(in_arrays, 3),
        "modes": sorted({v.mode_name for v in vehicles}),
        "armed": sum(v.armed for v in vehicles),
        "lowest_m": round(min(v.altitude for v in vehicles), 2),
    }
