"""An in-process vehicle on a fake clock and transport, for fast behaviour tests.

:class:`Rig` feeds packed MAVLink to :meth:`Vehicle.on_datagram`, runs physics steps
(optionally with the wall clock running faster than the physics, as when the fleet skips
steps), and parses what the vehicle sent.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim import Vehicle
from vehicle_sim.fleet import DEFAULT_HOME

SYSID = 7
PEER = ("127.0.0.1", 14550)


class Transport:
    """A transport that keeps every datagram the vehicle sends."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append(data)


class Rig:
    """One vehicle of ``flavour`` on a fake clock (s) starting at 1000, armable after
    ``boot_time`` s of physics (SIM_BOOT_TIME; 0: at once)."""

    def __init__(self, flavour: str, boot_time: float = 0.0) -> None:
        self.t = 1000.0
        self.v = Vehicle(SYSID, flavour, DEFAULT_HOME, clock=lambda: self.t)
        self.v.set_param("SIM_BOOT_TIME", boot_time)
        self.tr = Transport()
        self.v.attach(self.tr, [])
        self.enc = mavlink.MAVLink(None, 255, 190)
        self._parser = mavlink.MAVLink(None)
        self._read = 0
        self._pending: list[Any] = []

    def send(self, msg: Any) -> None:
        """Deliver one message to the vehicle."""
        self.v.on_datagram(bytes(msg.pack(self.enc)), PEER)

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG; returns the COMMAND_ACK result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(mavlink.MAVLink_command_long_message(SYSID, 1, cmd, 0, *p))
        self._pull()
        acks = [m for m in self._pending if m.get_type() == "COMMAND_ACK" and m.command == cmd]
        assert acks, f"no COMMAND_ACK for {cmd}"
        return int(acks[-1].result)

    def run(self, seconds: float, wall_per_step: float | None = None) -> None:
        """``seconds`` of physics; the clock advances ``wall_per_step`` s per step."""
        dt = self.v.dt
        for _ in range(round(seconds / dt)):
            self.t += dt if wall_per_step is None else wall_per_step
            self.v.step()
            self.v.service()

    def _pull(self) -> None:
        for data in self.tr.sent[self._read:]:
            self._pending.extend(self._parser.parse_buffer(data) or [])
        self._read = len(self.tr.sent)

    def received(self) -> list[Any]:
        """Messages the vehicle sent since the last call."""
        self._pull()
        out, self._pending = self._pending, []
        return out

    def texts(self) -> list[str]:
        """STATUSTEXTs sent since the last call to :meth:`received`."""
        return [m.text for m in self.received() if m.get_type() == "STATUSTEXT"]

    def gcs_heartbeat(self) -> None:
        """A GCS HEARTBEAT from system 255."""
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def setpoint(self, type_mask: int, pos: tuple[float, float, float] = (0, 0, 0),
                 vel: tuple[float, float, float] = (0, 0, 0), yaw: float = 0.0,
                 yaw_rate: float = 0.0, frame: int = mavlink.MAV_FRAME_LOCAL_NED) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (NED, SI)."""
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            0, SYSID, 1, frame, type_mask, *pos, *vel, 0, 0, 0, yaw, yaw_rate))

    def take_off(self, alt: float = 3.0) -> None:
        """Arm and climb to ``alt`` m the flavour's way (ArduPilot in GUIDED)."""
        v = self.v
        if v.flavour.name == "px4":
            v.set_param("MIS_TAKEOFF_ALT", alt)
            v.set_param("MPC_TKO_SPEED", 3.0)
            assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == 0
        else:
            assert self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == 0
            assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
            assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == 0
        self.run(alt / 1.0 + 2.0)
        assert v.armed and abs(v.altitude - alt) < 0.3, v.snapshot()

    def heartbeat(self) -> Any:
        """The vehicle's HEARTBEAT, freshly encoded."""
        self.received()
        self.v.telemetry.send_heartbeat()
        return [m for m in self.received() if m.get_type() == "HEARTBEAT"][-1]
