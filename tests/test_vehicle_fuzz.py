"""Property-based fuzzing of a vehicle's receive path (hypothesis), in process.

Random datagrams, mutated valid frames and random field values for every message type a
vehicle handles go through :meth:`Vehicle.on_datagram`, then the physics runs. Whatever
arrives, the vehicle never raises, no handler fails, every non-empty datagram moves a
counter, the state stays finite, and it still answers a command afterwards.
"""

from __future__ import annotations

import math
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from vehicle_rig import PEER, SYSID, Transport

from vehicle_sim import Vehicle
from vehicle_sim.fleet import DEFAULT_HOME
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS

FUZZ = settings(deadline=None, max_examples=200,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1),
}
_COMMANDS = [
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE,
    mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink.MAV_CMD_DO_REPOSITION,
]
_PARAM_NAMES = sorted({s.name for s in ARDUPILOT_PARAMS} | {s.name for s in PX4_PARAMS})
# fields steered to values that reach the handlers (the rest stay fully random)
_BIASED: dict[str, st.SearchStrategy[Any]] = {
    "target_system": st.sampled_from([SYSID, SYSID, 0, 1, 255]),
    "target_component": st.sampled_from([1, 1, 0, 190]),
    "command": st.one_of(st.sampled_from(_COMMANDS), st.integers(0, 2**16 - 1)),
    "param_id": st.one_of(st.sampled_from(_PARAM_NAMES).map(str.encode),
                          st.binary(max_size=16)),
    "type_mask": st.one_of(st.sampled_from([3135, 3576, 3527, 3520, 3072, 0xDF8, 0xDC7]),
                           st.integers(0, 2**16 - 1)),
    "coordinate_frame": st.sampled_from([0, 1, 3, 5, 6, 7, 8, 9, 11, 200]),
    "base_mode": st.sampled_from([1, 0, 129, 217]),
    "custom_mode": st.sampled_from([0, 4, 5, 6, 9, 17, 6 << 16, (4 << 16) | (3 << 24), 99]),
}
_COMMAND_FLOATS = st.one_of(
    st.sampled_from([0.0, 1.0, 4.0, 6.0, 21196.0, 2989.0, 33.0, 148.0, 242.0, -1.0, 1e5,
                     math.nan, math.inf, -math.inf]),
    st.floats(width=32))


def _field(cls: Any, name: str, ftype: str, length: int) -> st.SearchStrategy[Any]:
    if name in _BIASED:
        return _BIASED[name]
    if name.startswith("param") and ftype == "float":
        return _COMMAND_FLOATS
    if ftype == "char":
        return st.binary(max_size=length)
    if ftype in ("float", "double"):
        one: st.SearchStrategy[Any] = st.floats(width=32 if ftype == "float" else 64)
    else:
        lo, hi = _INT_RANGES[ftype]
        one = st.integers(lo, hi)
    return st.lists(one, min_size=length, max_size=length) if length else one


def message_strategy(msg_id: int) -> st.SearchStrategy[Any]:
    """Instances of message ``msg_id`` with random (partly steered) field values."""
    cls = mavlink.mavlink_map[msg_id]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = {n: _field(cls, n, t, lengths[n])
              for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)}
    return st.fixed_dictionaries(fields).map(lambda kw: cls(**kw))


def _handled_ids() -> list[int]:
    return sorted(Vehicle(SYSID, "ardupilot", DEFAULT_HOME)._handlers)


HANDLED = _handled_ids()
MESSAGES = st.one_of([message_strategy(i) for i in HANDLED])


class Rig:
    """A vehicle on a fake clock and transport."""

    def __init__(self, flavour: str) -> None:
        self.t = 1000.0
        self.v = Vehicle(SYSID, flavour, DEFAULT_HOME, clock=lambda: self.t)
        self.v.set_param("SIM_BOOT_TIME", 0.0)
        self.tr = Transport()
        self.v.attach(self.tr, [])
        self.enc = mavlink.MAVLink(None, 255, 190)
        self.enc1 = mavlink1.MAVLink(None, 255, 190)

    def pack(self, msg: Any, v1: bool = False) -> bytes:
        """The frame of ``msg``, signed with the vehicle's key once a fuzzed SETUP_SIGNING
        turned signing on (so the vehicle can still be checked for life)."""
        if v1 and msg.id < 256:
            return bytes(msg.pack(self.enc1))
        key = self.v.signing.key
        signing = self.enc.signing
        if key != signing.secret_key:
            signing.secret_key, signing.sign_outgoing = key, key is not None
            signing.timestamp = max(signing.timestamp, self.v.signing.state.timestamp + 1)
        return bytes(msg.pack(self.enc))

    def feed(self, data: bytes) -> None:
        st_ = self.v.stats
        before = st_.rx_datagrams, st_.rx_messages + st_.rx_dropped
        self.v.on_datagram(data, PEER)
        assert st_.rx_datagrams == before[0] + 1
        if data:
            assert st_.rx_messages + st_.rx_dropped > before[1], data  # counted somewhere

    def command(self, cmd: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.v.on_datagram(self.pack(mavlink.MAVLink_command_long_message(
            SYSID, 1, cmd, 0, *p)), PEER)

    def take_off(self) -> None:
        """Arm and climb to 3 m the flavour's way, through the receive path."""
        if self.v.px4:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
        else:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
        self.run(1.5)
        assert self.v.armed and self.v.altitude > 1.0, self.v.snapshot()

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.v.dt)):
            self.t += self.v.dt
            self.v.step()
            self.v.service()

    def check_alive(self) -> None:
        """State finite, no handler failed, and a command is still answered."""
        v = self.v
        assert v.stats.rx_handler_errors == 0
        state = (*v.position_ned, *v.velocity_ned, v.pm.yaw, v.battery.soc)
        assert all(math.isfinite(x) for x in state), v.snapshot()
        self.tr.sent.clear()
        self.v.on_datagram(self.pack(mavlink.MAVLink_command_long_message(
            SYSID, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)), PEER)
        parser = mavlink.MAVLink(None)
        replies = [m for d in self.tr.sent for m in parser.parse_buffer(d) or []]
        acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mavlink.MAV_RESULT_ACCEPTED
        assert any(m.get_type() == "HEARTBEAT" for m in replies)


def _mutate(frame: bytes, ops: list[tuple[int, int, int]]) -> bytes:
    b = bytearray(frame)
    for kind, pos, val in ops:
        if not b:
            break
        i = pos % len(b)
        if kind == 0:
            b[i] ^= 1 << (val % 8)
        elif kind == 1:
            del b[i:]
        elif kind == 2:
            b.insert(i, val & 0xFF)
        else:
            b[i] = val & 0xFF
    return bytes(b)


FLAVOUR = st.sampled_from(["ardupilot", "px4"])


@FUZZ
@given(flavour=FLAVOUR, datagrams=st.lists(st.binary(max_size=400), min_size=1, max_size=8))
def test_random_bytes(flavour: str, datagrams: list[bytes]) -> None:
    r = Rig(flavour)
    for d in datagrams:
        r.feed(d)
    r.run(0.2)
    r.check_alive()


@FUZZ
@given(flavour=FLAVOUR, msgs=st.lists(MESSAGES, min_size=1, max_size=4),
       ops=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 300), st.integers(0, 255)),
                    min_size=1, max_size=6),
       v1=st.booleans())
def test_mutated_valid_frames(flavour: str, msgs: list[Any], ops: list[tuple[int, int, int]],
                              v1: bool) -> None:
    r = Rig(flavour)
    frames = b"".join(r.pack(m, v1) for m in msgs)
    r.feed(_mutate(frames, ops))
    r.feed(frames)  # the intact frames after the mangled ones still parse
    r.run(0.2)
    r.check_alive()


@FUZZ
@given(flavour=FLAVOUR, msgs=st.lists(MESSAGES, min_size=1, max_size=12), v1=st.booleans(),
       airborne=st.booleans())
def test_random_field_values_of_every_handled_message(flavour: str, msgs: list[Any],
                                                      v1: bool, airborne: bool) -> None:
    r = Rig(flavour)
    if airborne:  # armed and flying as well as on the ground: more of the handlers' branches
        r.take_off()
    for m in msgs:
        r.feed(r.pack(m, v1))
        r.run(0.05)
    r.run(0.5)
    r.check_alive()


def test_every_handled_message_type_is_generated() -> None:
    names = {mavlink.mavlink_map[i].msgname for i in HANDLED}
    assert {"COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
            "SET_POSITION_TARGET_GLOBAL_INT", "PARAM_SET", "PARAM_REQUEST_READ",
            "PARAM_REQUEST_LIST", "SET_MODE", "MISSION_REQUEST_LIST", "TIMESYNC",
            "REQUEST_DATA_STREAM", "HEARTBEAT"} <= names
