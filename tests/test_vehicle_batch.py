"""SteadyFlight (vehicle_sim.batch) against the vehicles' own step: the same flights.

Two identical groups of vehicles (in a steady wind) on one fake clock get the same
datagrams; one is stepped by :meth:`Vehicle.step`, the other by :class:`SteadyFlight`.
Their states must agree (to rounding: numpy's hypot may differ from math.hypot in the
last bit) after every event of a drawn flight: setpoints of each kind the arrays fly and
of kinds they do not, silences that run into GUID_TIMEOUT or PX4's offboard loss, mode
changes. So must their telemetry, frame by frame: the arrays pack the high-rate messages'
payloads of the vehicles they hold (vehicle_sim.batch_telemetry), the vehicles their own
(the fields to float32's last bit and an integer's last unit, for that rounding).
"""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import FleetConfig, Vehicle
from vehicle_sim.batch import _MESSAGE_ROWS, KIND, SteadyFlight
from vehicle_sim.physics import Wind
from vehicle_sim.vehicle.telemetry import ARRAY_ENCODED

M = mavlink
DT = 0.01  # s
PEER = ("127.0.0.1", 14550)
COUNT = 3
ALT = 10.0  # m
WIND = 3.0  # m/s, steady (gusts are the vehicle's own step)
TOLERANCE = 1e-9  # m, m/s, m/s^2, rad, s
KEY = bytes(range(32))  # the signing key of a signed pair
FLOAT32_REL = 2.0 ** -22  # two units in the last place of a float32 field
AP_STREAM_HZ = 10  # ArduPilot's streams asked for with REQUEST_DATA_STREAM
AP_QUATERNION_US = 50_000  # and ATTITUDE_QUATERNION with SET_MESSAGE_INTERVAL
# SET_POSITION_TARGET type masks (bits: 0-2 position, 3-5 velocity, 6-8 acceleration
# ignored, 10 yaw, 11 yaw rate ignored)
MASKS = {"accel": 3135, "vel": 3527, "pos": 3576, "posvel": 3520, "posvelacc": 3072}
YAW_IGNORE, YAW_RATE_IGNORE = 1024, 2048
GUIDED = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
LOITER = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
OFFBOARD = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
HOLD = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)  # PX4 AUTO_LOITER


class _Sent:
    """A transport that keeps every datagram a vehicle sends."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def sendto(self, data: bytes, _addr: tuple[str, int]) -> None:
        self.frames.append(data)


class _Group:
    """``COUNT`` vehicles of ``flavour`` on the clock ``t``, stepped one by one or by a
    :class:`SteadyFlight`, each sending to a :class:`_Sent`."""

    def __init__(self, flavour: str, t: list[float], batched: bool,
                 key: bytes | None = None) -> None:
        def now() -> float:
            return t[0]

        cfg = FleetConfig(count=COUNT, flavour=flavour, spacing=20.0)
        self.vehicles = [Vehicle(1 + k, flavour, cfg.vehicle_home(k), dt=DT, clock=now,
                                 wind=Wind(speed=WIND, direction=120.0 * k), signing_key=key)
                         for k in range(COUNT)]
        for v in self.vehicles:
            v.set_param("SIM_BOOT_TIME", 0.0)
            if not v.px4:
                v.set_param("GUID_OPTIONS", 48)  # the agent's acceleration form
        self.sent = [_Sent() for _ in self.vehicles]
        for v, sent in zip(self.vehicles, self.sent, strict=True):
            v.attach(sent, [])
        self.flight = SteadyFlight(self.vehicles, DT, min_vehicles=1) if batched else None
        self.most_in_arrays = 0

    def step(self) -> None:
        if self.flight is not None:
            self.flight.step()
            self.most_in_arrays = max(self.most_in_arrays, self.flight.count)
        else:
            for v in self.vehicles:
                v.step()
        for v in self.vehicles:
            v.service()

    def state(self) -> list[tuple[tuple[Any, ...], list[float]]]:
        """Per vehicle: (discrete state, floats)."""
        if self.flight is not None:
            self.flight.refresh_all()
        out = []
        for v in self.vehicles:
            pm, t, c, b = v.pm, v.target, v.control, v.battery
            floats = [*pm.pos, *pm.vel, *pm.acc, pm.yaw, pm.yaw_rate, v.sim_time, b.soc,
                      b.consumed_mah, b.current, *c.shaped, *c.integral, *t.vel, *t.acc,
                      *(t.pos or ()), *v.cmd_acc, v.yaw_target]
            out.append(((v.mode_name, v.armed, v.landed, t.kind, t.pos is None,
                         v.failsafes.active), floats))
        return out


class _Pair:
    """The same vehicles twice: one group stepped by itself, one by a SteadyFlight."""

    def __init__(self, flavour: str, signed: bool = False) -> None:
        self.t = [1000.0]
        key = KEY if signed else None
        self.own = _Group(flavour, self.t, batched=False, key=key)
        self.batch = _Group(flavour, self.t, batched=True, key=key)
        self.enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        if signed:
            self.enc.signing.secret_key = KEY
            self.enc.signing.sign_outgoing = True
            self.enc.signing.link_id = 1
            self.enc.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.px4 = flavour == "px4"
        self.compared = 0  # frames of each group compared so far
        self.array_frames = 0  # of them, frames of ARRAY_ENCODED

    def send(self, k: int, msg: Any) -> None:
        frame = bytes(msg.pack(self.enc))
        for group in (self.own, self.batch):
            group.vehicles[k].on_datagram(frame, PEER)

    def command(self, cmd: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        for k in range(COUNT):
            self.send(k, M.MAVLink_command_long_message(1 + k, 1, cmd, 0, *p))

    def heartbeat(self) -> None:
        for k in range(COUNT):
            self.send(k, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                     0, 0, 0, 3))

    def run(self, steps: int) -> None:
        for _ in range(steps):
            self.t[0] += DT
            self.own.step()
            self.batch.step()

    def setpoint(self, k: int, form: str, values: list[float], yaw_bits: int) -> None:
        mask = MASKS[form] & ~yaw_bits
        x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate = values
        z = -ALT + z
        if self.px4 and form == "posvelacc":  # the agent's PX4 form: global, AMSL
            home = self.own.vehicles[k].home
            lat = home.lat + x / 111_000.0
            lon = home.lon + y / (111_000.0 * math.cos(math.radians(home.lat)))
            self.send(k, M.MAVLink_set_position_target_global_int_message(
                0, 1 + k, 1, M.MAV_FRAME_GLOBAL_INT, mask, round(lat * 1e7), round(lon * 1e7),
                home.alt - z, vx, vy, vz, ax, ay, az, yaw, yaw_rate))
            return
        self.send(k, M.MAVLink_set_position_target_local_ned_message(
            0, 1 + k, 1, M.MAV_FRAME_LOCAL_NED, mask, x, y, z, vx, vy, vz, ax, ay, az, yaw,
            yaw_rate))

    def take_off(self) -> None:
        self.heartbeat()
        if not self.px4:
            for k in range(COUNT):
                self.send(k, M.MAVLink_request_data_stream_message(
                    1 + k, 1, M.MAV_DATA_STREAM_ALL, AP_STREAM_HZ, 1))
            self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         AP_QUATERNION_US)
            self.command(M.MAV_CMD_DO_SET_MODE, *GUIDED)
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT)
        self.run(round(8.0 / DT))
        if self.px4:
            for _ in range(10):
                for k in range(COUNT):
                    self.setpoint(k, "posvelacc", [0.0] * 11, YAW_IGNORE | YAW_RATE_IGNORE)
                self.run(10)
            self.command(M.MAV_CMD_DO_SET_MODE, *OFFBOARD)

    def assert_same(self, when: str) -> None:
        self.assert_inputs_held(when)
        own, batch = self.own.state(), self.batch.state()
        for k, ((d1, f1), (d2, f2)) in enumerate(zip(own, batch, strict=True)):
            assert d1 == d2, f"vehicle {k + 1} {when}: {d1} != {d2}"
            assert len(f1) == len(f2), f"vehicle {k + 1} {when}"
            worst = max(abs(a - b) for a, b in zip(f1, f2, strict=True))
            assert worst <= TOLERANCE, f"vehicle {k + 1} {when}: {worst} apart\n{f1}\n{f2}"
        self.assert_same_telemetry(when)

    def assert_inputs_held(self, when: str) -> None:
        """The inputs a heartbeat or setpoint cannot change (the rows after the message
        rows, which alone are gathered again after one) are still those the vehicle's
        objects give, for every vehicle in the arrays."""
        flight = self.batch.flight
        assert flight is not None
        for v in self.batch.vehicles:
            k = v.batch_row
            if flight.active[k]:
                fresh = flight._inputs(v, flight.u[KIND, k])[_MESSAGE_ROWS:]
                assert flight.u[_MESSAGE_ROWS:, k].tolist() == list(fresh), \
                    f"vehicle {k + 1} {when}"

    def assert_same_telemetry(self, when: str) -> None:
        """Both groups sent the same frames since the last call: types, sequence numbers
        and time_boot_ms exactly, the other fields to rounding (but the wall clock's
        SYSTEM_TIME.time_unix_usec)."""
        for k in range(COUNT):
            own = self.own.sent[k].frames[self.compared:]
            batch = self.batch.sent[k].frames[self.compared:]
            assert len(own) == len(batch), f"vehicle {k + 1} {when}: frame counts differ"
            for a, b in zip(own, batch, strict=True):
                ma, mb = (mavlink.MAVLink(None).decode(bytearray(f)) for f in (a, b))
                what = f"vehicle {k + 1} {when}: {ma} != {mb}"
                assert (ma.get_type(), ma.get_seq()) == (mb.get_type(), mb.get_seq()), what
                if ma.get_msgId() in ARRAY_ENCODED:
                    self.array_frames += 1
                for name in set(ma.get_fieldnames()) - {"time_unix_usec"}:
                    x, y = getattr(ma, name), getattr(mb, name)
                    if isinstance(x, float):
                        assert math.isclose(x, y, rel_tol=FLOAT32_REL, abs_tol=1e-9), what
                    elif isinstance(x, int) and name != "time_boot_ms":
                        assert abs(x - y) <= 1, what
                    else:
                        assert x == y, what
        self.compared = len(self.own.sent[0].frames)


_small = st.floats(-3.0, 3.0, allow_nan=False)
_setpoint = st.tuples(
    st.sampled_from(sorted(MASKS)),
    st.lists(_small, min_size=11, max_size=11),
    st.sampled_from([YAW_IGNORE | YAW_RATE_IGNORE, YAW_RATE_IGNORE, YAW_IGNORE]))
_event = st.one_of(
    st.tuples(st.just("setpoints"), st.lists(_setpoint, min_size=COUNT, max_size=COUNT),
              st.integers(1, 25)),
    st.tuples(st.just("silence"), st.integers(50, 350)),
    st.tuples(st.just("mode"), st.integers(0, COUNT - 1)),
)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(events=st.lists(_event, min_size=5, max_size=15))
def test_steady_flight_flies_as_each_vehicle_s_own_step(flavour: str,
                                                       events: list[Any]) -> None:
    pair = _Pair(flavour)
    pair.take_off()
    pair.assert_same("after the take-off")
    for i, event in enumerate(events):
        if event[0] == "setpoints":
            for k, (form, values, yaw_bits) in enumerate(event[1]):
                pair.setpoint(k, form, values, yaw_bits)
            pair.run(event[2])
        elif event[0] == "silence":
            pair.run(event[1])
        else:
            mode = (LOITER, GUIDED) if not pair.px4 else (HOLD, OFFBOARD)
            msg = M.MAVLink_command_long_message(1 + event[1], 1, M.MAV_CMD_DO_SET_MODE, 0,
                                                 *mode[0], *([0.0] * (7 - len(mode[0]))))
            pair.send(event[1], msg)
            pair.run(20)
            msg = M.MAVLink_command_long_message(1 + event[1], 1, M.MAV_CMD_DO_SET_MODE, 0,
                                                 *mode[1], *([0.0] * (7 - len(mode[1]))))
            pair.send(event[1], msg)
            pair.run(5)
        if i % 10 == 0:
            pair.heartbeat()
        pair.assert_same(f"after event {i} {event[0]}")
    assert pair.batch.most_in_arrays > 0  # (the hover after the climb is steady at least)
    assert pair.batch.flight is not None and pair.batch.flight.telemetry.packs > 0
    assert pair.array_frames > 0


def test_a_vehicle_whose_offboard_signal_runs_out_as_it_returns_is_not_taken_in():
    """Found by the property test above: PX4 back in OFFBOARD with a setpoint about to
    expire fails over at its own first step; taken into the arrays, it had its yaw target
    and shaped acceleration set for a step it never flew there."""
    pair = _Pair("px4")
    pair.take_off()
    accel = [0.0] * 6 + [0.5, 0.0, 0.0] + [2.5, 0.0]  # and a yaw of 2.5 rad
    for k in range(COUNT):
        pair.setpoint(k, "accel", accel, YAW_RATE_IGNORE)
    pair.run(10)
    pair.run(300)  # the offboard signal lost: POSCTL
    for k in range(COUNT):
        pair.setpoint(k, "accel", accel, YAW_RATE_IGNORE)
    pair.run(80)
    for mode, steps in ((HOLD, 20), (OFFBOARD, 5)):
        pair.send(2, M.MAVLink_command_long_message(3, 1, M.MAV_CMD_DO_SET_MODE, 0, *mode,
                                                    *([0.0] * (7 - len(mode)))))
        pair.run(steps)
    pair.assert_same("after the return to OFFBOARD")


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_the_agent_s_setpoint_form_is_flown_in_the_arrays(flavour: str, signed: bool) -> None:
    pair = _Pair(flavour, signed)
    pair.take_off()
    assert pair.batch.flight is not None
    drops = 0
    for i in range(60):
        if i == 30:  # (by now every vehicle is in the arrays)
            drops = pair.batch.flight.drops
        for k in range(COUNT):
            form = "posvelacc" if pair.px4 else "accel"
            sign = 1.0 if (i // 20) % 2 == 0 else -1.0
            pair.setpoint(k, form, [0.0] * 6 + [0.5 * sign, 0.5 * sign] + [0.0] * 3,
                          YAW_IGNORE | YAW_RATE_IGNORE)
        pair.run(5)
        if i % 20 == 0:
            pair.heartbeat()
    assert pair.batch.most_in_arrays == COUNT
    assert pair.batch.flight.drops == drops  # setpoints, heartbeats leave the vehicles there
    pair.assert_same("after 3 s of the agent's setpoints")
    packed = {M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
              M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT}
    assert packed == ARRAY_ENCODED
    assert pair.batch.flight.telemetry.packs >= len(packed)
    assert all(v.mode_name in ("GUIDED", "OFFBOARD") for v in pair.batch.vehicles)
