"""``swarm-bridge bench conformance``: one scripted MAVLink exchange sent to the real
firmware and to vehicle_sim's matching flavour, the answers diffed.

Per autopilot (ArduCopter SITL vs vehicle_sim ``ardupilot``, PX4 SIH vs vehicle_sim
``px4``) one vehicle gets the same script (:class:`Script`): arming while not ready,
streams (unrequested, REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL,
MAV_CMD_REQUEST_MESSAGE of AUTOPILOT_VERSION, PROTOCOL_VERSION, an unknown id),
parameters (PARAM_REQUEST_READ by name, index, unknown name and index, the whole list;
PARAM_SET valid, out of range, unknown name, wrong type, NaN), modes (DO_SET_MODE and
SET_MODE, valid and unknown), unknown commands (COMMAND_LONG, COMMAND_INT), the mission
count, then, once the autopilot arms: an arm refused by the mode, takeoff, a second
takeoff in the air, SET_POSITION_TARGET_LOCAL_NED velocity and acceleration setpoints,
LAND.

Each step's answer is a record of key fields (:mod:`swarm_bridge.bench.answers`): the
COMMAND_ACK result, the message types that came back, PARAM_VALUE name / type / index,
the STATUSTEXT kind (the text before its first ``:``, digits as ``#``), the mode, whether
the vehicle moved as told; ``_`` fields are shown, never compared. :func:`diff` lists the
compared fields that differ; :data:`KNOWN_DIFFERENCES` says why those that remain do
(the README's "Conformance with the firmware" table is the same list).

Both backends run at real time and at once (:func:`compare`), one vehicle each; a
firmware boot takes 20-30 s (ArduCopter) or 5 s (PX4) before it arms.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.agent.take_control import STREAMS, ArduPilotTakeControl
from swarm_bridge.bench.answers import (
    Difference,
    Record,
    Transcript,
    decoded,
    format_report,
    param_record,
    reply,
    result_name,
    types_of,
    unexplained,
)
from swarm_bridge.bench.answers import diff as answers_diff
from swarm_bridge.bench.exchange import GRACE, Exchange
from swarm_bridge.sitl.firmware import ARDUCOPTER, PX4, Home, missing_reason, running_firmware

M = mavlink
HOME = Home(47.397742, 8.545594, 488.0)
FLAVOUR = {ARDUCOPTER: "ardupilot", PX4: "px4"}
UNKNOWN_COMMAND = 32123  # no MAV_CMD has this number
UNKNOWN_MESSAGE = 12999  # no message has this id
UNKNOWN_CUSTOM_MODE = 99
PX4_AUTO_TAKEOFF = (4 << 16) | (2 << 24)  # custom_mode of PX4's AUTO.TAKEOFF
PROTOCOL_VERSION = 300  # message id; pymavlink's ardupilotmega dialect lacks it
PROTOCOL_VERSION_TYPE = f"UNKNOWN_{PROTOCOL_VERSION}"  # how pymavlink names it then
CONNECT_TIMEOUT = 30.0  # s for a booting firmware's TCP port to open
SIM_GRACE = 0.3  # s: vehicle_sim's texts come with the answer
ARM_EVERY = 2.0  # s between arm attempts while waiting for the autopilot to be ready
ARM_TIMEOUT = 120.0  # s
SETPOINT_RATE = 10.0  # Hz
MIN_DV = 0.2  # m/s gained in 3 s of 1 m/s^2 north that counts as following it: PX4 gains
# only 0.5-1.0 (its acceleration-only response, issue 13 item 2; sizes are bench firmware's)
HEARTBEAT_TIMEOUT = 6.0  # s: a loaded SITL can miss its 1 Hz HEARTBEAT for seconds
PARAM_TIMEOUT = 3.0  # s a PARAM_VALUE (or MISSION_COUNT) may take; silence is an answer too
MASK_VELOCITY = 0b0000_1101_1100_0111  # 3527: velocity only, yaw ignored
MASK_ACCEL = 0b0000_1100_0011_1111  # 3135: acceleration only, yaw ignored


@dataclass(frozen=True)
class Profile:
    """What the script sends to one autopilot: its parameter names, mode numbers, modes.

    Modes are MAV_CMD_DO_SET_MODE params 2 and 3 (ArduPilot: custom mode, 0; PX4: main,
    sub). ``legacy_mode`` is a SET_MODE custom_mode. Parameters are (name, value,
    MAV_PARAM_TYPE).
    """

    kind: str
    read_param: str
    set_param: tuple[str, float, int]
    out_of_range: tuple[str, float, int]
    restore: tuple[str, float, int]
    wrong_type: tuple[str, float, int]
    control_mode: tuple[float, float]
    refusing_mode: tuple[float, float]
    unknown_mode: tuple[float, float]
    legacy_mode: int
    extra_modes: dict[str, tuple[float, float]] = field(default_factory=dict)
    takeoff_alt: float = math.nan  # NAV_TAKEOFF param7 (ArduPilot: m above home)


I8, I16, I32, F = (M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_INT32,
                   M.MAV_PARAM_TYPE_REAL32)
PROFILES = {
    ARDUCOPTER: Profile(
        ARDUCOPTER, read_param="GUID_TIMEOUT", set_param=("WPNAV_SPEED", 900.0, F),
        out_of_range=("DISARM_DELAY", 300.0, I8), restore=("DISARM_DELAY", 10.0, I8),
        wrong_type=("FS_GCS_TIMEOUT", 6.0, I32), control_mode=(4, 0), refusing_mode=(9, 0),
        unknown_mode=(UNKNOWN_CUSTOM_MODE, 0), legacy_mode=5, takeoff_alt=5.0),
    PX4: Profile(
        PX4, read_param="MIS_TAKEOFF_ALT", set_param=("MPC_XY_CRUISE", 6.0, F),
        out_of_range=("COM_OBL_RC_ACT", 99.0, I32), restore=("COM_OBL_RC_ACT", 0.0, I32),
        wrong_type=("COM_DL_LOSS_T", 12.0, F), control_mode=(4, 3), refusing_mode=(4, 6),
        unknown_mode=(UNKNOWN_CUSTOM_MODE, 0), legacy_mode=(3 << 16),
        extra_modes={"OFFBOARD without setpoints": (6, 0)}),
}
AGENT_STREAMS = tuple((M.mavlink_map[mid].msgname, rate or AgentConfig().stream_rate)
                      for mid, rate
                      in (*STREAMS, *ArduPilotTakeControl.EXTRA_STREAMS))
"""The messages ``swarm-bridge agent`` asks for with SET_MESSAGE_INTERVAL (EKF_STATUS_REPORT
of ArduPilot only; PX4 is asked too), and their rates (Hz)."""
CHECKED_STREAMS = (*AGENT_STREAMS, ("LOCAL_POSITION_NED", 10.0))
"""The streams asked for here: the agent's, and the local velocity that the setpoint
steps measure (:func:`fastest_north`)."""
CAPABILITY_BITS = ("MAVLINK2", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
                   "MISSION_INT", "PARAM_ENCODE_BYTEWISE", "PARAM_ENCODE_C_CAST")

_BOOT = ("vehicle_sim is ready to arm at once; the firmware refuses while it boots (20-30 s "
         "ArduCopter, about 5 s PX4): the boot delay of issue 13 item 3")
_ORIGIN = ("ArduCopter sends LOCAL_POSITION_NED only once its EKF has an origin (20-30 s "
           "after boot); vehicle_sim's origin is its home from the start")
KNOWN_DIFFERENCES: dict[str, dict[tuple[str, str], str]] = {
    ARDUCOPTER: {
        ("arm while not ready", "ack"): _BOOT,
        ("arm while not ready", "text"): _BOOT,
        ("REQUEST_DATA_STREAM all 4 Hz", "types"): _ORIGIN,
        ("requested streams flowing", "types"): _ORIGIN,
    },
    PX4: {
        ("arm while not ready", "ack"): _BOOT,
        ("arm while not ready", "text"): _BOOT,
        ("PARAM_SET valid", "param_values"): (
            "PX4 sends the new value twice (the answer, then its parameter-change "
            "broadcast); vehicle_sim once"),
        ("PARAM_SET out of range", "param_values"): (
            "PX4 sends the new value twice (the answer, then its parameter-change "
            "broadcast); vehicle_sim once"),
        ("PARAM_SET NaN", "read_back"): (
            "PX4 stores a NaN; vehicle_sim refuses non-finite values (the project's rule: "
            "bad input never reaches a controller) and answers with the kept value"),
    },
}
"""(step, field) -> why vehicle_sim answers differently from that firmware, by firmware:
the README's "Conformance with the firmware" table lists the same."""


# ---------------------------------------------------------------- the script
class Script:
    """The exchange with one autopilot; :meth:`run` fills :attr:`transcript`."""

    def __init__(self, ex: Exchange, profile: Profile, modelled: frozenset[str]) -> None:
        self.ex = ex
        self.p = profile
        self.modelled = modelled
        self.transcript: Transcript = {}

    def record(self, step: str, record: Record) -> None:
        self.transcript[step] = record

    # helpers ---------------------------------------------------------
    def set_mode(self, main: float, sub: float) -> list[Any]:
        return self.ex.command(M.MAV_CMD_DO_SET_MODE,
                               (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))

    def mode(self) -> int | None:
        hb = self.ex.wait("HEARTBEAT", HEARTBEAT_TIMEOUT)
        return None if hb is None else int(hb.custom_mode)

    def arm(self, arm: bool = True, force: bool = False) -> list[Any]:
        magic = 21196.0 if force else 0.0
        return self.ex.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, magic))

    def armed(self) -> bool:
        hb = self.ex.wait("HEARTBEAT", HEARTBEAT_TIMEOUT)
        return bool(hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def param(self, name: str, value: float, ptype: int) -> list[Any]:
        self.ex.mav.param_set_send(self.ex.target, 1, name.encode(), value, ptype)
        return self.ex.answer(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                              timeout=PARAM_TIMEOUT)

    def read(self, name: str = "", index: int = -1) -> list[Any]:
        self.ex.mav.param_request_read_send(self.ex.target, 1, name.encode(), index)
        return self.ex.answer(lambda m: m.get_type() == "PARAM_VALUE" and (
            m.param_id == name if index < 0 else m.param_index == index), timeout=PARAM_TIMEOUT)

    def setpoints(self, seconds: float, mask: int, vel: tuple[float, float, float] = (0, 0, 0),
                  acc: tuple[float, float, float] = (0, 0, 0)) -> list[Any]:
        """Stream SET_POSITION_TARGET_LOCAL_NED (NED m/s, m/s^2) at SETPOINT_RATE for
        ``seconds``; return what arrived meanwhile."""
        got: list[Any] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.mav.set_position_target_local_ned_send(
                0, self.ex.target, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, *vel, *acc, 0, 0)
            got += self.ex.collect(1.0 / SETPOINT_RATE)
        return got

    # steps -----------------------------------------------------------
    def run(self) -> Transcript:
        ex = self.ex
        hb = ex.wait("HEARTBEAT", 60.0)
        if hb is None:
            raise RuntimeError("no HEARTBEAT within 60 s")
        self.record("boot heartbeat", {
            "type": hb.type, "autopilot": hb.autopilot,
            "custom_mode_enabled": bool(hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            "armed": bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
            "custom_mode": hb.custom_mode, "_system_status": hb.system_status})
        t0 = time.monotonic()
        got = self.arm()
        record = reply(got, M.MAV_CMD_COMPONENT_ARM_DISARM, True)
        record["_s_after_heartbeat"] = round(time.monotonic() - t0, 1)
        self.record("arm while not ready", record)
        if self.armed():
            self.arm(False, force=True)
        self.streams()
        self.versions()
        self.parameters()
        self.modes()
        self.unknown_commands()
        ex.mav.mission_request_list_send(ex.target, 1, M.MAV_MISSION_TYPE_MISSION)
        got = ex.answer(lambda m: m.get_type() == "MISSION_COUNT", timeout=PARAM_TIMEOUT)
        count = next((m.count for m in got if m.get_type() == "MISSION_COUNT"), None)
        ex.mav.mission_ack_send(ex.target, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
        self.record("MISSION_REQUEST_LIST", {"count": count})
        self.flight()
        return self.transcript

    def streams(self) -> None:
        ex = self.ex
        self.record("unrequested streams",
                    {"types": types_of(ex.collect(2.0), self.modelled - {"HEARTBEAT"})})
        ex.mav.request_data_stream_send(ex.target, 1, M.MAV_DATA_STREAM_ALL, 4, 1)
        self.record("REQUEST_DATA_STREAM all 4 Hz",
                    {"types": types_of(ex.collect(3.0), self.modelled - {"HEARTBEAT"})})
        for name, hz in CHECKED_STREAMS:
            mid = getattr(M, f"MAVLINK_MSG_ID_{name}")
            got = ex.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, (mid, 1e6 / hz))
            self.record(f"SET_MESSAGE_INTERVAL {name}",
                        reply(got, M.MAV_CMD_SET_MESSAGE_INTERVAL))
        wanted = frozenset(name for name, _ in CHECKED_STREAMS)
        self.record("requested streams flowing", {"types": types_of(ex.collect(2.0), wanted)})
        got = ex.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, (UNKNOWN_MESSAGE, 1e5))
        self.record("SET_MESSAGE_INTERVAL unknown id", reply(got, M.MAV_CMD_SET_MESSAGE_INTERVAL))
        got = ex.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,))
        record = reply(got, M.MAV_CMD_GET_MESSAGE_INTERVAL)
        iv = next((m for m in got if m.get_type() == "MESSAGE_INTERVAL"), None)
        record["message_interval"] = iv is not None
        record["_interval_us"] = None if iv is None else iv.interval_us
        self.record("GET_MESSAGE_INTERVAL GLOBAL_POSITION_INT", record)

    def requested(self, step: str, command: int, params: tuple[float, ...],
                  answer: str) -> list[Any]:
        got = self.ex.command(command, params)
        record = reply(got, command)
        record["answer"] = any(m.get_type() == answer for m in got)
        self.record(step, record)
        return got

    def versions(self) -> None:
        got = self.requested("REQUEST_MESSAGE AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_MESSAGE,
                             (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,), "AUTOPILOT_VERSION")
        version = next((m for m in got if m.get_type() == "AUTOPILOT_VERSION"), None)
        if version is not None:
            self.transcript["REQUEST_MESSAGE AUTOPILOT_VERSION"].update(
                capabilities=[b for b in CAPABILITY_BITS if version.capabilities
                              & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{b}")],
                _capabilities=[e.name.removeprefix("MAV_PROTOCOL_CAPABILITY_") for bit, e
                               in M.enums["MAV_PROTOCOL_CAPABILITY"].items()
                               if version.capabilities & bit and bit < (1 << 32)],
                _flight_sw_version=f"{version.flight_sw_version:#010x}")
        self.requested("REQUEST_AUTOPILOT_CAPABILITIES",
                       M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), "AUTOPILOT_VERSION")
        self.requested("REQUEST_MESSAGE PROTOCOL_VERSION", M.MAV_CMD_REQUEST_MESSAGE,
                       (PROTOCOL_VERSION,), PROTOCOL_VERSION_TYPE)
        self.requested("REQUEST_PROTOCOL_VERSION", M.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,),
                       PROTOCOL_VERSION_TYPE)
        self.requested("REQUEST_MESSAGE unknown id", M.MAV_CMD_REQUEST_MESSAGE,
                       (UNKNOWN_MESSAGE,), "UNKNOWN")

    def parameters(self) -> None:
        p = self.p
        name = p.read_param
        self.record("PARAM_REQUEST_READ by name", param_record(self.read(name), name))
        got = param_record(self.read(index=0), index=0)
        got.pop("name", None)
        got.pop("type", None)
        self.record("PARAM_REQUEST_READ index 0", got)
        self.record("PARAM_REQUEST_READ unknown name",
                    param_record(self.read("NO_SUCH_PARAM"), "NO_SUCH_PARAM"))
        self.record("PARAM_REQUEST_READ index out of range",
                    param_record(self.read(index=30000), index=30000))
        self.param_list()
        self.record("PARAM_SET valid", self.set_record(*p.set_param))
        self.record("PARAM_SET out of range", self.set_record(*p.out_of_range))
        self.param(*p.restore)
        self.record("PARAM_SET unknown name", self.set_record("NO_SUCH_PARAM", 1.0, F))
        self.record("PARAM_SET wrong type", self.set_record(*p.wrong_type))
        name, _, ptype = p.set_param
        self.record("PARAM_SET NaN", self.set_record(name, math.nan, ptype))

    def set_record(self, name: str, value: float, ptype: int) -> Record:
        """A PARAM_SET's answer, and whether the value read back afterwards is the one set
        (``read_back``: the value a PARAM_REQUEST_READ gives afterwards)."""
        wire = value
        if self.p.kind == PX4 and ptype in (I8, I16, I32):
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        record = param_record(self.param(name, wire, ptype), name)
        back = [m for m in self.read(name) if m.get_type() == "PARAM_VALUE"
                and m.param_id == name]
        record["read_back"] = decoded(back[0], self.p.kind == PX4) if back else None
        return record

    def param_list(self) -> None:
        ex = self.ex
        ex.mav.param_request_list_send(ex.target, 1)
        seen: set[int] = set()
        count = None
        quiet_until = time.monotonic() + 5.0
        while time.monotonic() < quiet_until:
            for m in ex.collect(0.5):
                if m.get_type() == "PARAM_VALUE":
                    seen.add(m.param_index)
                    count = m.param_count
                    quiet_until = time.monotonic() + 3.0
            if count is not None and len(seen) >= count:
                break
        self.record("PARAM_REQUEST_LIST", {
            "complete": count is not None and set(range(count)) <= seen,
            "_count": count, "_received": len(seen)})

    def modes(self) -> None:
        p = self.p
        got = self.set_mode(*p.control_mode)
        record = reply(got, M.MAV_CMD_DO_SET_MODE)
        record["mode_changed"] = self.mode() == custom_mode(p.kind, *p.control_mode)
        self.record("DO_SET_MODE valid", record)
        before = self.mode()
        got = self.set_mode(*p.unknown_mode)
        record = reply(got, M.MAV_CMD_DO_SET_MODE)
        record["_mode"] = self.mode()
        record["mode_kept"] = record["_mode"] == before
        self.record("DO_SET_MODE unknown custom mode", record)
        for step, mode in p.extra_modes.items():
            got = self.set_mode(*mode)
            record = reply(got, M.MAV_CMD_DO_SET_MODE)
            record["_mode"] = self.mode()
            record["mode_kept"] = record["_mode"] == before
            self.record(step, record)
            self.set_mode(*p.control_mode)
        ex = self.ex
        for step, cm in (("SET_MODE valid", p.legacy_mode),
                         ("SET_MODE unknown custom mode", UNKNOWN_CUSTOM_MODE)):
            ex.mav.set_mode_send(ex.target, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, cm)
            got = ex.answer(lambda m: m.get_type() == "COMMAND_ACK")
            ack = next((m for m in got if m.get_type() == "COMMAND_ACK"), None)
            record = reply(got)
            record["ack"] = None if ack is None else result_name(ack.result)
            record["ack_command"] = None if ack is None else ack.command
            record["_mode"] = self.mode()
            self.record(step, record)
        self.set_mode(*p.control_mode)

    def unknown_commands(self) -> None:
        got = self.ex.command(UNKNOWN_COMMAND, (1.0,))
        self.record("COMMAND_LONG unknown command", reply(got, UNKNOWN_COMMAND))
        got = self.ex.command(UNKNOWN_COMMAND, (1.0,), use_int=True)
        self.record("COMMAND_INT unknown command", reply(got, UNKNOWN_COMMAND))

    def wait_armed(self) -> Record:
        """Arm in the control mode every :data:`ARM_EVERY` s until accepted."""
        deadline = time.monotonic() + ARM_TIMEOUT
        tries = 0
        while time.monotonic() < deadline:
            tries += 1
            got = self.arm()
            if reply(got, M.MAV_CMD_COMPONENT_ARM_DISARM)["ack"] == "MAV_RESULT_ACCEPTED":
                return {"ack": "MAV_RESULT_ACCEPTED", "_tries": tries}
            self.ex.collect(ARM_EVERY)
        raise RuntimeError(f"not armable within {ARM_TIMEOUT:g} s")

    def flight(self) -> None:
        p, ex = self.p, self.ex
        got = ex.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan,
                                                 p.takeoff_alt))
        record = reply(got, M.MAV_CMD_NAV_TAKEOFF)
        record["mode_kept"] = self.mode() == custom_mode(p.kind, *p.control_mode)
        self.record("NAV_TAKEOFF disarmed", record)
        self.set_mode(*p.control_mode)
        self.record("arm when ready", self.wait_armed())
        self.arm(False)
        self.record("disarmed on the ground", {"armed": self.armed()})
        got = self.set_mode(*p.refusing_mode)
        self.record("DO_SET_MODE LAND disarmed", reply(got, M.MAV_CMD_DO_SET_MODE))
        self.record("arm in LAND",
                    reply(self.arm(), M.MAV_CMD_COMPONENT_ARM_DISARM, readiness=True))
        if self.armed():
            self.arm(False, force=True)
        self.set_mode(*p.control_mode)
        self.requested("REQUEST_MESSAGE HOME_POSITION", M.MAV_CMD_REQUEST_MESSAGE,
                       (M.MAVLINK_MSG_ID_HOME_POSITION,), "HOME_POSITION")
        self.wait_armed()
        got = ex.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan,
                                                 p.takeoff_alt))
        record = reply(got, M.MAV_CMD_NAV_TAKEOFF)
        climbed = ex.wait("GLOBAL_POSITION_INT", 25.0, lambda m: m.relative_alt > 1500)
        record["climbs"] = climbed is not None
        self.record("NAV_TAKEOFF armed", record)
        done = ex.wait("HEARTBEAT", 20.0, lambda m: m.custom_mode != PX4_AUTO_TAKEOFF)
        # PX4's AUTO_TAKEOFF ends in AUTO_LOITER; ArduCopter stays in GUIDED
        self.record("mode after takeoff", {"custom_mode": None if done is None
                                           else done.custom_mode})
        got = ex.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan,
                                                 p.takeoff_alt))
        self.record("NAV_TAKEOFF flying", reply(got, M.MAV_CMD_NAV_TAKEOFF))
        self.setpoint_steps()
        got = ex.command(M.MAV_CMD_NAV_LAND)
        self.record("NAV_LAND", reply(got, M.MAV_CMD_NAV_LAND))

    def setpoint_steps(self) -> None:
        p, ex = self.p, self.ex
        north = (1.5, 0.0, 0.0)
        self.setpoints(1.0, MASK_VELOCITY, vel=north)
        if p.kind == PX4:  # the mode is changed while the setpoints keep coming
            ex.mav.command_long_send(ex.target, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                     M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0)
            got = self.setpoints(1.5, MASK_VELOCITY, vel=north)
            self.record("DO_SET_MODE OFFBOARD with setpoints", reply(got, M.MAV_CMD_DO_SET_MODE))
        got = self.setpoints(3.0, MASK_VELOCITY, vel=north)
        vx = fastest_north(got)
        self.record("velocity setpoint north", {"moves_north": vx > 0.7, "_vx_max": vx,
                                                "_mode": last_mode(got)})
        got = self.setpoints(2.0, MASK_VELOCITY)  # no pause: PX4 would leave OFFBOARD
        v0 = next((float(m.vx) for m in reversed(got) if m.get_type() == "LOCAL_POSITION_NED"),
                  math.nan)
        got = self.setpoints(3.0, MASK_ACCEL, acc=(1.0, 0.0, 0.0))
        dv = fastest_north(got) - v0
        self.record("acceleration setpoint north", {"accelerates_north": dv > MIN_DV,
                                                    "_dv_max": dv, "_mode": last_mode(got)})
        self.setpoints(2.0, MASK_VELOCITY)
        ex.collect(0.5)


def last_mode(msgs: list[Any]) -> int | None:
    """The custom_mode of the last HEARTBEAT among ``msgs`` (None without one)."""
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    return int(beats[-1].custom_mode) if beats else None


def fastest_north(msgs: list[Any]) -> float:
    """The highest north velocity (m/s, NED) of the LOCAL_POSITION_NEDs among ``msgs``
    (NaN without one): how far a setpoint got the vehicle, whatever a stall later did."""
    return max((float(m.vx) for m in msgs if m.get_type() == "LOCAL_POSITION_NED"),
               default=math.nan)


def custom_mode(kind: str, main: float, sub: float) -> int:
    """The HEARTBEAT custom_mode DO_SET_MODE params 2, 3 ask for."""
    if kind == PX4:
        return (int(main) << 16) | (int(sub) << 24)
    return int(main)


# ---------------------------------------------------------------- backends and diff
def modelled_types(flavour: str) -> frozenset[str]:
    """The message types vehicle_sim's ``flavour`` can send as streams."""
    from vehicle_sim import Home as SimHome
    from vehicle_sim.vehicle import Vehicle

    vehicle = Vehicle(1, flavour, SimHome(HOME.lat, HOME.lon, HOME.alt))
    return frozenset(M.mavlink_map[mid].msgname for mid in vehicle.telemetry.senders)


def exchange(connection: str, sysid: int, kind: str, grace: float = GRACE) -> Transcript:
    """Run the script over ``connection`` against autopilot ``sysid`` of ``kind``
    (``grace``: s waited for more replies after each answer)."""
    deadline = time.monotonic() + CONNECT_TIMEOUT
    while True:
        try:
            ex = Exchange(connection, sysid, grace)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1.0)
    try:
        return Script(ex, PROFILES[kind], modelled_types(FLAVOUR[kind])).run()
    finally:
        ex.close()


def firmware_transcript(kind: str, folder: Path) -> Transcript:
    """The script's answers from one freshly booted ``kind`` firmware process."""
    with running_firmware(kind, [HOME], folder) as fleet:
        vehicle = fleet.vehicles[0]
        return exchange(vehicle.connection, vehicle.sysid, kind)


def sim_transcript(kind: str, *args: str) -> Transcript:
    """The script's answers from vehicle_sim's flavour matching ``kind``, a ``vehicle-sim``
    process of its own (``args``: further command-line arguments) so that it keeps its
    pace whatever this process does."""
    from vehicle_sim.testing import SimProcess

    home = f"--home={HOME.lat},{HOME.lon},{HOME.alt}"
    with SimProcess(1, FLAVOUR[kind], 1, args=(home, *args)) as vehicles:
        return exchange(vehicles[0].connection, vehicles[0].sysid, kind, SIM_GRACE)


def compare(kind: str, folder: Path) -> tuple[Transcript, Transcript]:
    """(firmware, vehicle_sim) transcripts of ``kind``, both exchanges run at once (each
    in real time; a firmware working directory under ``folder``)."""
    with ThreadPoolExecutor(2) as pool:
        firmware = pool.submit(firmware_transcript, kind, folder)
        sim = pool.submit(sim_transcript, kind)
        return firmware.result(), sim.result()


def diff(kind: str, firmware: Transcript, sim: Transcript) -> list[Difference]:
    """:func:`swarm_bridge.bench.answers.diff` with ``kind``'s known differences."""
    return answers_diff(firmware, sim, KNOWN_DIFFERENCES[kind])


def register(kinds: argparse._SubParsersAction) -> None:
    parser = kinds.add_parser("conformance", help="firmware vs vehicle_sim, same MAVLink "
                              "exchange, answers diffed", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kinds", nargs="+", choices=(ARDUCOPTER, PX4),
                        default=[ARDUCOPTER, PX4], help="autopilots to compare")
    parser.add_argument("--out", type=Path, default=None,
                        help="write both transcripts and the differences as JSON")
    parser.set_defaults(func=run_bench)


def run_bench(args: argparse.Namespace) -> int:
    """Run the exchange on each firmware and vehicle_sim; 1 when a difference is new."""
    results: dict[str, Any] = {}
    new = 0
    with tempfile.TemporaryDirectory(prefix="bench-conformance-") as tmp:
        for kind in args.kinds:
            reason = missing_reason(kind)
            if reason is not None:
                print(f"== {kind}: skipped: {reason}")
                continue
            firmware, sim = compare(kind, Path(tmp))
            differences = diff(kind, firmware, sim)
            new += len(unexplained(differences))
            print(format_report(kind, differences))
            results[kind] = {"firmware": firmware, "vehicle_sim": sim,
                             "differences": [d.__dict__ for d in differences]}
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=2, default=str))
    return 1 if new else 0
